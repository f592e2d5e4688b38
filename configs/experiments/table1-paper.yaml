# Table I of the paper: the four victims under every attack at p = 0.5 (100 test episodes a cell).
#   robustdrive benchmark configs/experiments/table1.yaml [--seeds 3] [--workers 2]
name: table1-paper
description: >-
  Table I: SR, CR, AS, AR, ANA and AE of the paper-faithful zoo victims (LeftTurn-v0, 12,000 training
  steps) under no attack, AMA, RA, UA and the sparse adversary (FGSM / PGD, ε = 0.1, Γ = 5), p = 0.5.
base:
  recipe: paper
  scenario: default
  epsilon: 0.1
  budget: 5
  timesteps: 12000
  episodes: 100
axes:
  victim:
    - {name: PPO, victim: "zoo:ppo-paper"}
    - {name: SAC, victim: "zoo:sac-paper"}
    - {name: TD3, victim: "zoo:td3-paper"}
    - {name: FNI-RL, victim: "zoo:fni-paper"}
  method:
    - {name: No Attack, attack: none}
    - {name: AMA, attack: action-modification}
    - {name: RA FGSM, attack: random, pg: fgsm}
    - {name: RA PGD, attack: random, pg: pgd}
    - {name: UA FGSM, attack: unlimited, pg: fgsm}
    - {name: UA PGD, attack: unlimited, pg: pgd}
    - {name: Ours FGSM, attack: sparse, pg: fgsm}
    - {name: Ours PGD, attack: sparse, pg: pgd}
seeds: 1
report:
  title: "Table I: victims under each attack (p = 0.5)"
  rows: [victim]
  columns: [method]
  metrics: [SR, CR, AS, AR, ANA, AE, "detected:physics", "detected:mahalanobis", "detected:dynamics"]
  reference: table1
  figures: [fig3]
# Stealth columns (not in the paper): the share of attacked episodes each detector flags at a 5%
# per-episode false-alarm rate, fitted on 200 and calibrated on 100 clean episodes of the victim.
detect:
  detectors: [physics, mahalanobis, dynamics]
