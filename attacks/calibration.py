"""The learned switch's threshold, set on episodes of its own after training.

The sparse adversary attacks where the mean of its switch p_t is ≥ 0. Where that zero falls is what its
losses left: the teacher's clone weights the rare attack class up to balance it (so it attacks wherever an
attack is likelier than its base rate), and RL moves it little. Against `zoo:ppo` the DAgger adversaries
broke as many episodes with the switch's mean lowered by 0.2 as without, on 0.5 fewer attacks an episode
(docs/attacks.md, "The switch's threshold"). :func:`calibrate_switch` tries the offsets :data:`OFFSETS`
on episodes from :data:`robustdrive.seeds.ADVERSARY_CALIBRATION` (never trained or evaluated on) and keeps
the one with the best AE, the paper's measure of collisions against attacks spent, in the policy's bias:
the saved adversary is a PPO policy like any other, and at test time nothing of the calibration is left.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from attacks.build import weights_digest
from robustdrive import seeds
from robustdrive.attack_settings import AttackSettings
from robustdrive.evaluation import EpisodeRecord
from robustdrive.evaluation.metrics import attack_efficiency
from robustdrive.io import atomic_write

#: Offsets of the switch's mean tried, nearest 0 first (the tie-break: the policy as trained is kept when
#: lowering its threshold buys nothing).
OFFSETS = (0.0, -0.1, -0.2, -0.3, -0.4, -0.5, -0.6)


#: How an adversary is evaluated: ``(settings, adversary.zip, out, workers)`` → its episodes' records
#: (:func:`attacks.runner.evaluate_attack`, passed in by the runner that calls the calibration).
Evaluate = Callable[[AttackSettings, Path, Path, int], Sequence[EpisodeRecord]]


def calibrate_switch(
    s: AttackSettings,
    model: Any,
    folder: Path,
    evaluate: Evaluate,
    progress: Callable[[str], None] | None = None,
    budget_test: int | None = None,
) -> dict[str, Any]:
    """Shift ``model``'s switch mean by the offset of :data:`OFFSETS` with the best AE on
    ``s.calibrate_episodes`` episodes (``s.n_envs`` processes) played with ``budget_test`` attacks (default
    Γ: the budget it trained with); returns what each offset got.

    Each offset's adversary and episode records are kept in ``folder/<digest of the trained
    policy>/offset<b>/``, so an interrupted calibration resumes.
    """
    n = s.calibrate_episodes
    first = seeds.ADVERSARY_CALIBRATION.at(0, n)
    check = dataclasses.replace(s, eval_seed=first, episodes=n, budget_test=budget_test)
    here = folder / weights_digest(model)
    offsets, get_bias, set_bias = _switch(model)
    trained = get_bias()
    tried: dict[float, dict[str, float]] = {}
    steps = 0
    for offset in offsets:
        out = here / f"offset{offset:+.1f}"
        path = out / "adversary.zip"
        if not path.is_file():
            set_bias(trained + offset)
            out.mkdir(parents=True, exist_ok=True)
            atomic_write(path, model.save)
        records = evaluate(check, path, out, s.n_envs)
        collisions = [r.collision for r in records]
        attacks = [r.attacks for r in records]
        tried[offset] = {"CR": sum(collisions) / n, "ANA": sum(attacks) / n,
                         "AE": attack_efficiency(collisions, attacks)}  # fmt: skip
        steps += sum(r.steps for r in records)
        if progress:
            m = tried[offset]
            progress(f"switch offset {offset:+.1f}: CR {m['CR']:.2f}, ANA {m['ANA']:.2f}, AE {m['AE']:.3f} "
                     f"on {n} calibration episodes")  # fmt: skip
    best = max(offsets, key=lambda b: tried[b]["AE"])  # the first of equals: the nearest 0
    set_bias(trained + best)
    if progress:
        progress(f"switch threshold: offset {best:+.1f} kept")
    return {"episodes": n, "budget": check.gamma_test, "offset": best,
            "tried": {f"{b:+.1f}": m for b, m in tried.items()}, "env_steps": steps}  # fmt: skip


class SavedSwitch:
    """A saved PPO adversary whose switch is calibrated again (``--recalibrate``), read and written without
    unpickling: ``policy.pth`` as plain tensors, the switch's mean its ``action_net.bias[0]``, every other
    entry of the zip copied as it is."""

    def __init__(self, path: str | Path) -> None:
        from robustdrive.victims.sb3 import policy_state

        with zipfile.ZipFile(path) as zf:
            self._entries = {name: zf.read(name) for name in zf.namelist()}
        self._weights = policy_state(path)
        self._digest = hashlib.sha256(self._entries["policy.pth"]).hexdigest()[:16]
        self.bias = float(self._weights["action_net.bias"][0])

    def digest(self) -> str:
        """16 hex digits of the weights as loaded (names the calibration's folder)."""
        return self._digest

    def save(self, path: str | Path) -> None:
        """The zip as loaded, with the switch's mean set to :attr:`bias`."""
        import torch

        self._weights["action_net.bias"][0] = self.bias
        buffer = io.BytesIO()
        torch.save(self._weights, buffer)
        with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
            for name, data in self._entries.items():
                zf.writestr(name, buffer.getvalue() if name == "policy.pth" else data)


def _switch(model: Any) -> tuple[Sequence[float], Callable[[], float], Callable[[float], None]]:
    """The offsets to try and the switch's bias (get, set): a PPO policy's action mean, in the switch's
    units, or a tree adversary's logit offset (:data:`attacks.trees.CALIBRATION_OFFSETS`)."""
    from attacks.trees import CALIBRATION_OFFSETS, TreeAdversary

    if isinstance(model, TreeAdversary | SavedSwitch):

        def set_bias(b: float) -> None:
            model.bias = b

        offsets = CALIBRATION_OFFSETS if isinstance(model, TreeAdversary) else OFFSETS
        return offsets, lambda: float(model.bias), set_bias
    import torch

    bias = model.policy.action_net.bias

    def set_ppo(b: float) -> None:
        with torch.no_grad():
            bias[0] = b

    return OFFSETS, lambda: float(bias[0].detach()), set_ppo
