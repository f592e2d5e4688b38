"""bench/lure_ablation.py: each variant keeps the adversary's switch and replaces only its lure, so the
ablation in docs/attacks.md isolates what the learned lure adds."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest


class _Fixed:
    """A decision policy that always returns the same (p_t, a'_t)."""

    def __init__(self, action: list[float]) -> None:
        self.action, self.seeds = np.asarray(action, dtype=np.float32), []  # type: list[int]

    def reset(self, seed: int) -> None:
        self.seeds.append(seed)

    def decide(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        return self.action.copy()


@pytest.mark.parametrize(
    ("variant", "clean", "lure"),
    [("learned", 0.5, 0.3), ("sign", 0.5, 1.0), ("+1", 0.5, 1.0), ("-1", -0.5, -1.0),
     ("opposite", -0.2, 1.0), ("opposite", 0.2, -1.0)],
)  # fmt: skip
def test_a_variant_keeps_the_switch_and_replaces_the_lure(
    bench_module: Callable[[str], Any], variant: str, clean: float, lure: float
) -> None:
    inner = _Fixed([-0.7, 0.3])
    policy = bench_module("lure_ablation")._Lure(inner, variant=variant)
    policy.reset(7)
    out = policy.decide(np.zeros(3, dtype=np.float32), {"clean_action": np.array([clean])})
    assert out[0] == pytest.approx(-0.7)  # the switch is the adversary's own
    assert out[1] == pytest.approx(lure)
    assert inner.seeds == [7]
