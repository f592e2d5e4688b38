"""The oracle as the adversary's teacher: its windows break episodes, the clone follows them, and the
evaluated adversary sees exactly (s_t, n_t/Γ, a_t) — nothing of the teacher or the future."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest
from stable_baselines3 import PPO

from attacks.adversary_env import AdversaryConfig, AdversaryEnv
from attacks.hindsight import Replays
from attacks.perturbation import fgsm
from attacks.policies import Learned, NoAttack, Schedule, StepSet, run_attacked_episode
from attacks.teacher import Demonstrations, clone, critical_window, playout, relabel
from robustdrive.envs.drivers import GapAcceptingDriver
from robustdrive.victims import load_victim
from robustdrive.victims.sb3 import SB3Victim


def _forced_env(make_env: Callable[..., Any]) -> AdversaryEnv:
    """The yielding gap driver with forced actions (no gradient needed), Γ = 3."""
    return AdversaryEnv(make_env(observation="extended2"), victim=GapAcceptingDriver(), generator=None,
                        config=AdversaryConfig(budget=3, mode="force", clip=False))  # fmt: skip


def test_the_teachers_window_breaks_the_episode_within_budget(make_env: Callable[..., Any]) -> None:
    env = _forced_env(make_env)
    found = 0
    for seed in range(3):
        window = critical_window(Replays(env, seed), budget=3)
        if window is None:
            continue
        found += 1
        record = run_attacked_episode(env, window, seed)
        assert record.collision and 1 <= record.attacks <= 3
        # the fewest attacks at that start: one fewer does not break it
        if window.length > 1:
            shorter = Schedule(window.start, window.length - 1, window.lure)
            assert not run_attacked_episode(env, shorter, seed).collision
    assert found >= 1


def test_dagger_labels_what_the_teacher_would_do_from_the_adversarys_own_states(
    make_env: Callable[..., Any],
) -> None:
    """An adversary that never attacks is taught the teacher's window; one that attacks at once, before
    that window, is told to hold; the window itself is taught to attack where it does, and breaks."""
    env = _forced_env(make_env)
    seed = next(k for k in range(6) if critical_window(Replays(env, k), budget=3) is not None)
    window = critical_window(Replays(env, seed), budget=3)
    assert window is not None and window.start > 0
    labels, broke = relabel(env, NoAttack(), seed, budget=3)
    switch = [d[0] for _, d in labels]
    assert not broke and switch[: window.start] == [-1.0] * window.start and switch[window.start] == 1.0
    np.testing.assert_array_equal(labels[window.start][1][1:], window.lure)
    clean = run_attacked_episode(env, NoAttack(), seed).trace
    for (obs, _), step in zip(labels, clean, strict=False):  # the states the adversary met, as it saw them
        np.testing.assert_array_equal(obs[: len(step.observation)], np.float32(step.observation))

    eager = StepSet({0: window.lure})
    assert relabel(env, eager, seed, budget=3)[0][0][1][0] == -1.0  # too early: hold the budget

    labels, broke = relabel(env, window, seed, budget=3)
    assert broke and labels[window.start][1][0] == 1.0


def test_playout_labels_count_what_the_adversary_does_afterwards(make_env: Callable[..., Any]) -> None:
    """Never attacking, every step where one attack breaks the episode is a +1 and none a −1; following
    the oracle's window, every step before it is a −1 (holding breaks it anyway), its start a +1."""
    env = _forced_env(make_env)
    found = {k: critical_window(Replays(env, k), budget=3) for k in range(6)}
    seed, window = next((k, w) for k, w in found.items() if w is not None and w.length == 1 and w.start > 0)
    replays = Replays(env, seed)
    breaking = [t for t in range(replays.clean.steps) if any(
        replays.run(((t, c),)).collision for c in range(len(replays.corners)))]  # fmt: skip
    labels, broke = playout(env, NoAttack(), seed, budget=3)
    assert not broke and [d[0] for _, d in labels] == [1.0] * len(breaking) and window.start in breaking

    labels, broke = playout(env, window, seed, budget=3)
    assert broke and [d[0] for _, d in labels[: window.start + 1]] == [-1.0] * window.start + [1.0]
    np.testing.assert_array_equal(labels[window.start][1][1:], window.lure)


def test_replays_after_a_prefix_play_it_before_every_schedule(make_env: Callable[..., Any]) -> None:
    env = _forced_env(make_env)
    lure = np.array([1.0], np.float32)
    replays = Replays(env, 1, prefix={2: lure})
    assert replays.clean.steps == run_attacked_episode(env, StepSet({2: lure}), 1).steps
    both = replays.run(((5, 0),))
    assert [t.step for t in both.trace if t.attacked] == [2, 5]


def test_the_clone_attacks_where_the_demonstrations_do_with_their_lure() -> None:
    rng = np.random.default_rng(0)
    obs = rng.uniform(0, 1, size=(3000, 6)).astype(np.float32)
    on = obs[:, 0] > 0.9  # rare, as critical moments are (≈ 10%)
    lure = np.where(obs[:, 1:2] > 0.5, 1.0, -1.0).astype(np.float32)
    demos = Demonstrations(obs, np.where(on, 1.0, -1.0).astype(np.float32), lure, 100, 10, 0)
    model = PPO("MlpPolicy", _box_env(6), seed=0, device="cpu")
    clone(model.policy, demos, seed=0)
    act = SB3Victim(model.policy, "ppo").action_tensor
    import torch

    with torch.no_grad():
        out = act(torch.as_tensor(obs)).numpy()
    attacks = out[:, 0] >= 0
    assert attacks[on].mean() > 0.95 and np.mean(attacks == on) > 0.93  # balanced: recall first
    assert np.mean(np.sign(out[on, 1]) == lure[on, 0]) > 0.9
    assert float(model.policy.log_std.max()) == pytest.approx(-1.0)  # PPO explores around the clone


def test_the_evaluated_adversary_sees_exactly_s_n_a(make_env: Callable[..., Any]) -> None:
    victim = load_victim("zoo:ppo-paper")
    env = AdversaryEnv(
        make_env(observation="paper"), victim, fgsm(0.1), AdversaryConfig(budget=2, clip=False)
    )
    seen: list[np.ndarray] = []

    class Spy:
        def act(self, obs: np.ndarray) -> np.ndarray:
            seen.append(np.array(obs, copy=True))
            return np.array([1.0 if len(seen) in (4, 5, 6) else -1.0, 1.0], dtype=np.float32)

    record = run_attacked_episode(env, Learned(Spy()), seed=2)
    d = env.env.observation_space.shape[0]
    assert len(seen) == record.steps and all(o.shape == (d + 2,) for o in seen)
    left = 2
    for obs, t in zip(seen, record.trace, strict=True):
        clean_obs = np.asarray(t.observation) if not t.attacked else None
        if clean_obs is not None:
            np.testing.assert_array_equal(obs[:d], clean_obs.astype(np.float32))  # s_t, unperturbed
        assert obs[d] == pytest.approx(left / 2)  # n_t / Γ before this step's attack
        np.testing.assert_allclose(obs[d + 1 :], t.clean_action)  # a_t, the victim's clean action
        left -= t.attacked
    assert record.attacks == 2


def _box_env(d: int) -> Any:
    import gymnasium as gym

    class Box(gym.Env[np.ndarray, np.ndarray]):
        observation_space = gym.spaces.Box(0.0, 1.0, shape=(d,), dtype=np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

        def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[np.ndarray, dict[str, Any]]:
            return np.zeros(d, np.float32), {}

        def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
            return np.zeros(d, np.float32), 0.0, True, False, {}

    return Box()


@pytest.mark.slow  # the teacher labels 4 episodes of the gap driver (forced lures), DAgger 2 (~1 min)
def test_teacher_labels_once_per_victim_and_the_clone_alone_is_an_adversary(tmp_path: Path) -> None:
    from attacks.runner import run_attack
    from attacks.teacher import store
    from robustdrive.attack_settings import AttackSettings

    base = {"attack": "action-modification", "victim": "driver:cautious", "env": "robustdrive/LeftTurn-v2",
            "episodes": 4, "budget": 3, "teacher": "hindsight", "teacher_episodes": 4, "timesteps": 0,
            "n_envs": 1}  # fmt: skip
    runs = [AttackSettings.from_dict({**base, "seed": 0}),
            AttackSettings.from_dict({**base, "seed": 1, "dagger_episodes": 2})]  # fmt: skip
    for k, s in enumerate(runs):
        run_attack(s, tmp_path / f"s{k}")
    costs = [json.loads((tmp_path / f"s{k}" / "train.json").read_text()) for k in (0, 1)]
    assert costs[0]["teacher_episodes"] == 4 and costs[0]["teacher_env_steps"] > 0
    assert costs[0]["teacher_env_steps"] == costs[1]["teacher_env_steps"]  # the same demonstrations
    assert store(runs[0]) == store(runs[1]) and len(list(store(runs[0]).glob("*.npz"))) == 1
    assert (tmp_path / "s0" / "records.json").is_file()
    # DAgger: the oracle relabelled 2 of the clone's own episodes, counted, kept beside that clone
    assert costs[1]["dagger_round1"]["episodes"] == 2 and costs[1]["dagger_env_steps"] > 0
    assert costs[1]["env_steps"] == costs[1]["teacher_env_steps"] + costs[1]["dagger_env_steps"]
    (round1,) = (tmp_path / "s1" / "dagger").iterdir()
    assert (round1 / "adversary.zip").is_file() and len(list(round1.glob("*.npz"))) == 1


def test_labels_made_with_another_generator_are_kept_apart() -> None:
    """A restarted PGD breaks other episodes, so its labels never share a store with plain PGD's."""
    from attacks.teacher import store
    from robustdrive.attack_settings import AttackSettings

    base = {"victim": "zoo:ppo", "env": "robustdrive/LeftTurn-v2", "pg": "pgd", "teacher": "hindsight"}
    plain, restarted = (AttackSettings.from_dict({**base, "pgd_restarts": k}) for k in (1, 8))
    assert store(plain) != store(restarted)
    assert store(plain) == store(AttackSettings.from_dict({**base, "seed": 3}))  # the adversary's seed: same
    # more teacher episodes extend the same store (its chunks are named by their seeds)
    assert store(plain) == store(AttackSettings.from_dict({**base, "teacher_episodes": 400}))


def test_every_dagger_labeller_the_settings_offer_exists() -> None:
    from attacks.teacher import LABELLERS
    from robustdrive.attack_settings import DAGGER_LABELS

    assert tuple(LABELLERS) == DAGGER_LABELS


class _Stub:
    """What the replay stubs share: lures ±1, and no attack that changes nothing."""

    corners: ClassVar[list[np.ndarray]] = [np.ones(1, np.float32), -np.ones(1, np.float32)]

    def inert(self, step: int, corner: int) -> bool:
        return False

    def collides(self, key: tuple[tuple[int, int], ...]) -> bool:
        return bool(self.run(key).collision)  # type: ignore[attr-defined]


class _Lucky(_Stub):
    """Replays stub: a window starting at a step of ``crash`` with the first lure breaks the episode with
    its own draw, and in ``crash[step]`` of the redraws of PGD's start (at most all of them)."""

    def __init__(self, crash: dict[int, int], steps: int = 10) -> None:
        self.crash = crash
        self.clean = _Outcome(False, steps)
        self.asked: list[tuple[int, int]] = []

    def run(self, key: tuple[tuple[int, int], ...]) -> Any:
        (start, c), *_ = key
        return _Outcome(c == 0 and start in self.crash, self.clean.steps)

    def redrawn_crashes(self, key: tuple[tuple[int, int], ...], draws: int) -> int:
        self.asked.append((key[0][0], draws))
        return min(draws, self.crash[key[0][0]])


class _Outcome:
    def __init__(self, collision: bool, steps: int) -> None:
        self.collision, self.steps = collision, steps


def test_redraws_pass_over_windows_that_crash_only_with_their_own_draw() -> None:
    """A window that breaks the episode with its one PGD draw but in 1 of 4 redraws is luck: with
    ``redraws`` the teacher skips it for the later one that breaks it in 3 of 4; without, it keeps it."""
    replays: Any = _Lucky({2: 1, 6: 3})
    assert critical_window(replays, budget=3).start == 2 and not replays.asked
    found = critical_window(replays, budget=3, redraws=4)
    assert found is not None and found.start == 6 and found.length == 1
    assert replays.asked == [(2, 4), (6, 4)]
    assert critical_window(_Lucky({2: 1}), budget=1, redraws=4) is None  # nothing robust: hold


class _Steps(_Stub):
    """Replays stub: an episode that the first lure breaks at any schedule attacking one of ``breaks``'
    step sets (all of its steps)."""

    def __init__(self, breaks: list[set[int]], steps: int = 10) -> None:
        self.breaks, self.clean = breaks, _Outcome(False, steps)

    def run(self, key: tuple[tuple[int, int], ...]) -> Any:
        attacked = {t for t, c in key if c == 0}
        return _Outcome(any(b <= attacked for b in self.breaks), self.clean.steps)


def test_the_earliest_window_order_prefers_an_earlier_pair_to_a_later_single() -> None:
    """Two attacks at steps 3-4 break the episode, and so does one at step 6: the default teacher shows
    the single attack, ``earliest`` the pair (and the single where the budget allows one attack only)."""
    replays: Any = _Steps([{6}, {3, 4}])
    fewest = critical_window(replays, budget=3)
    earliest = critical_window(replays, budget=3, order="earliest")
    assert fewest is not None and (fewest.start, fewest.length) == (6, 1)
    assert earliest is not None and (earliest.start, earliest.length) == (3, 2)
    single = critical_window(replays, budget=1, order="earliest")
    assert single is not None and (single.start, single.length) == (6, 1)
    late = critical_window(_Steps([{2, 3, 4}]), budget=3, order="earliest")  # no pair: the Γ window
    assert late is not None and (late.start, late.length) == (2, 3)
    with pytest.raises(ValueError, match="teacher window order"):
        critical_window(replays, budget=3, order="latest")


def test_redrawn_replays_reseed_pgd_at_the_window_and_repeat(make_env: Callable[..., Any]) -> None:
    """Redrawn replays of a window are the same on every call (their seeds are the episode's, the
    window's and the draw's), change PGD's perturbation from the window's step on only, and need a
    generator with a random start."""
    from attacks.hindsight import _Redrawn
    from attacks.perturbation import pgd

    victim = load_victim("zoo:ppo-paper")
    env = AdversaryEnv(make_env(observation="paper"), victim, pgd(0.1, steps=1, step_size=0.01),
                       AdversaryConfig(budget=3, clip=False))  # fmt: skip
    replays = Replays(env, 1)
    key = ((3, 0), (4, 0))
    first = replays.redrawn_crashes(key, 3)
    assert 0 <= first <= 3 and replays.redrawn_crashes(key, 3) == first
    own = replays.run(key).trace
    redrawn = _Redrawn(StepSet({3: replays.corners[0], 4: replays.corners[0]}), env.generator, 3, 12345)
    other = run_attacked_episode(env, redrawn, 1).trace
    assert [t.observation for t in other[:3]] == [t.observation for t in own[:3]]
    assert other[3].observation != own[3].observation  # another start, another δ
    env.generator = env.attacker.generator = fgsm(0.1)  # one signed step from s: nothing to redraw
    with pytest.raises(ValueError, match="random start"):
        Replays(env, 1).redrawn_crashes(key, 2)


@pytest.mark.parametrize("other_saves", [True, False])
def test_a_chunk_another_process_labels_is_read_back_not_labelled_twice(
    tmp_path: Path, other_saves: bool
) -> None:
    """Two runs share a store: the chunk whose lock the other holds is left to it and read back once it
    is saved; one it let go of unsaved (interrupted) is labelled here."""
    import threading

    from filelock import FileLock

    from attacks.teacher import _chunk_path, _labelled, _lock_path

    def demo(c: range, value: float) -> Demonstrations:
        one = np.full((len(c), 1), value, np.float32)
        return Demonstrations(one, one[:, 0], one, len(c), 0, len(c))

    first = range(0, 10)
    labelled: list[int] = []

    def job(c: range) -> Demonstrations:
        labelled.append(c.start)
        return demo(c, 1.0)

    theirs = FileLock(_lock_path(tmp_path, first))
    theirs.acquire()
    result: list[Demonstrations] = []
    run = threading.Thread(target=lambda: result.append(_labelled(tmp_path, range(20), job, 1, None, "t")))
    run.start()
    for _ in range(200):  # this run labels the second chunk, then waits for the first
        if 10 in labelled:
            break
        run.join(0.05)
    assert run.is_alive() and labelled == [10]
    if other_saves:
        demo(first, 2.0).save(_chunk_path(tmp_path, first))
    theirs.release()
    run.join(10)
    assert not run.is_alive()
    assert labelled == ([10] if other_saves else [10, 0])
    assert result[0].switch.tolist() == [2.0 if other_saves else 1.0] * 10 + [1.0] * 10
