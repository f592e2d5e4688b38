"""Packaged YAML configs (installed as ``robustdrive.configs``): scenarios, victims, attacks, experiments."""
