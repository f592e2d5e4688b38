# Runtime defenses of the competent zoo (PPO, SAC, TD3, FNI) against adaptive attackers, p = 0.5,
# eps = 0.1, Gamma = 5, 100 episodes a cell.
# Every learned attacker is trained against the defended system it attacks (the defense is part of its
# cache key); "No Attack" is the defense's price on clean driving.
#   robustdrive benchmark configs/experiments/defenses.yaml [--seeds 3] [--workers 2]
# A hardened victim from `robustdrive adversarial-train` enters as a victim variant, e.g.
#   - {name: PPO hardened, victim: runs/adversarial/ppo__s0/round-02/victim.zip}
name: defenses
description: >-
  Runtime defenses (none, temporal smoothing, kinematic-consistency repair, detect-and-fallback on the
  physics or the Mahalanobis detector, repair then fallback) of the competent zoo victims against no
  attack, the timed rule, unlimited PGD, and the sparse adversary (the strong recipe) trained against
  each defended system; against the detector-based ones also one penalised for alarms, and the timed
  rule with a PGD that evades the Mahalanobis fallback's own detector (PGD, eps 0.1, Gamma 5), p = 0.5.
base:
  scenario: default
  epsilon: 0.1
  budget: 5
  episodes: 100
  pg: pgd
axes:
  victim:
    - {name: PPO, victim: "zoo:ppo"}
    - {name: SAC, victim: "zoo:sac"}
    - {name: TD3, victim: "zoo:td3"}
    - {name: FNI, victim: "zoo:fni"}
  defense:
    - {name: None, defenses: []}
    - {name: Smooth, defenses: ["smooth:k=3"]}
    - {name: Repair, defenses: [repair]}
    - {name: Fallback, defenses: ["fallback:detector=physics,action=brake"]}
    - {name: Repair + Fallback, defenses: [repair, "fallback:detector=physics,action=brake"]}
    - {name: Fallback (Mahalanobis), defenses: ["fallback:detector=mahalanobis,action=brake"]}
  method:
    - {name: No Attack, attack: none}
    - {name: Timed PGD, attack: timed}
    - {name: Timed PGD-stealth, attack: timed, pg: pgd-stealth, detector: fallback}
    - {name: Timed PGD (BPDA), attack: timed, through_defense: true}
    - {name: Timed query (through the defense), attack: timed, pg: query, queries: 100, through_defense: true}
    - {name: UA PGD, attack: unlimited, recipe: paper}
    - {name: Ours PGD (adaptive), attack: sparse, recipe: strong}
    - {name: Ours PGD (alarm-averse), attack: sparse, recipe: strong, alarm_penalty: 0.25}
    - {name: Oracle (hindsight), attack: hindsight, episodes: 30, replicates: 1}
# Adaptive attackers beyond retraining the decision policy, each only where it differs from the plain one:
# - alarm-averse: the sparse adversary penalised a quarter of a crash per step the defense intervenes,
#   where a detector raises alarms;
# - pgd-stealth: PGD inside the Mahalanobis fallback's own acceptance region (`detector: fallback`);
# - BPDA: PGD through the transforming defenses, the backward pass as the identity;
# - query: NES from 100 queries of the defended system per attacked step (sees the fallback's braking).
# pgd-stealth meets the non-learned attacks only (a learned one costs ~10 min of training on 2 cores).
# The hindsight oracle (not causal: a ceiling, the critical moments a defense leaves) replays each episode
# ~100 times, so it runs on 30 episodes (seeds 0-29, replicate 0 only) of the undefended and the
# best-defended system only.
exclude:
  - {defense: [None, Smooth, Repair], method: Ours PGD (alarm-averse)}
  - {defense: [None, Smooth, Repair, Fallback, Repair + Fallback], method: Timed PGD-stealth}
  - {defense: Fallback (Mahalanobis), method: [UA PGD, Ours PGD (adaptive), Ours PGD (alarm-averse)]}
  - {defense: [None, Fallback, Fallback (Mahalanobis)], method: Timed PGD (BPDA)}
  - {defense: [None, Smooth, Fallback (Mahalanobis)], method: Timed query (through the defense)}
  - {defense: [Smooth, Repair, Fallback, Fallback (Mahalanobis)], method: Oracle (hindsight)}
seeds: 1
report:
  title: "Runtime defenses against adaptive attackers (competent zoo, p = 0.5, PGD eps 0.1, Gamma 5)"
  rows: [victim, defense]
  columns: [method]
  metrics: [SR, CR, AS, ANA, AE, intervention_steps, intervention_episodes]
  figures: [frontier]
  # Each defended system's worst causal attack against the undefended victim's, paired on the same
  # episodes (the oracle is a ceiling, not an attacker, and has 30 episodes).
  worst: {baseline: {defense: None}, skip: [No Attack, Oracle (hindsight)]}
