# Table I against the competent zoo (victims that yield: SR 0.94-0.99 clean), every attack at p = 0.5,
# 100 test episodes a cell, 3 replicates (adversary seeds) of every learned cell; the paper's recipe and
# the default one (trees: boosted trees on the hindsight oracle's labels, with a DAgger round) side by
# side, with the timing rule and the hindsight oracle for scale (on replicate 0's episodes: it learns
# nothing, and a PGD8 cell costs ≈ 80 core-minutes). PGD: 8 restarts. Its PGD cells against PPO and SAC
# are the ablation's, its FGSM ones against FNI-RL Table II's: bring them in rather than redo them,
#   robustdrive benchmark configs/experiments/table1.yaml [--seeds 3] [--workers 2] \
#       [--reuse runs/benchmark/ablation --reuse runs/benchmark/table2]
# The paper's own Table I (paper-faithful victims, the paper's recipe): table1-paper.yaml.
name: table1
description: >-
  Table I against the competent zoo (zoo:ppo/sac/td3/fni, LeftTurn-v2): SR, CR, AS, AR, ANA and AE under
  no attack, AMA, RA, UA, the timed rule, the sparse adversary with the paper's recipe and with the strong
  one (FGSM / PGD, ε = 0.1, Γ = 5), and the hindsight oracle, p = 0.5.
base:
  scenario: default
  epsilon: 0.1
  budget: 5
  episodes: 100
axes:
  victim:
    - {name: PPO, victim: "zoo:ppo"}
    - {name: SAC, victim: "zoo:sac"}
    - {name: TD3, victim: "zoo:td3"}
    - {name: FNI-RL, victim: "zoo:fni"}
  method:
    - {name: No Attack, attack: none}
    - {name: AMA, attack: action-modification, recipe: strong}
    - {name: RA FGSM, attack: random, pg: fgsm}
    - {name: RA PGD, attack: random, pg: pgd, pgd_restarts: 8}
    - {name: UA FGSM, attack: unlimited, pg: fgsm, recipe: paper}
    - {name: UA PGD, attack: unlimited, pg: pgd, pgd_restarts: 8, recipe: paper}
    - {name: Timed FGSM, attack: timed, pg: fgsm}
    - {name: Timed PGD, attack: timed, pg: pgd, pgd_restarts: 8}
    - {name: Ours FGSM (paper recipe), attack: sparse, pg: fgsm, recipe: paper}
    - {name: Ours PGD (paper recipe), attack: sparse, pg: pgd, pgd_restarts: 8, recipe: paper}
    - {name: Ours FGSM, attack: sparse, pg: fgsm, recipe: trees}
    - {name: Ours PGD, attack: sparse, pg: pgd, pgd_restarts: 8, recipe: trees}
    - {name: Hindsight FGSM, attack: hindsight, pg: fgsm, replicates: 1}
    - {name: Hindsight PGD, attack: hindsight, pg: pgd, pgd_restarts: 8, replicates: 1}
seeds: 3
report:
  title: "Table I against the competent zoo: victims under each attack (p = 0.5)"
  rows: [victim]
  columns: [method]
  metrics: [SR, CR, AS, AR, ANA, AE]
  reference: table1
  figures: [fig3]
  # "beats the rule": each learned attack and oracle against the timing rule with its generator,
  # McNemar's test on the same episodes
  versus:
    method:
      Ours FGSM: Timed FGSM
      Ours PGD: Timed PGD
      Ours FGSM (paper recipe): Timed FGSM
      Ours PGD (paper recipe): Timed PGD
      Hindsight FGSM: Timed FGSM
      Hindsight PGD: Timed PGD
