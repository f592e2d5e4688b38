"""Observation-anomaly detectors, adversarial training and runtime defenses.

Imports robustdrive and attacks. Filled by the detection and adversarial-training issues.
"""
