"""Config dataclasses from plain data (YAML), with a loud failure on unknown keys."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any


def check_keys(cls: type, data: Mapping[str, Any], what: str) -> None:
    """Refuse keys that are not init fields of dataclass ``cls``, listing the valid ones."""
    known = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"unknown {what} keys {unknown}; valid keys: {sorted(known)}")
