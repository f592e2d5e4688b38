# Table III of the paper against the competent zoo: every attack at the traffic densities flow-1 (p = 0.3)
# and flow-2 (p = 0.7), with the timing rule and the FGSM hindsight oracle (on replicate 0's episodes) for
# scale (the paper's victims: table3-paper.yaml). The PGD8 oracle is left out for its cost, ≈ 80
# core-minutes a cell: add {name: Hindsight PGD, attack: hindsight, pg: pgd, pgd_restarts: 8, replicates: 1}.
name: table3
description: >-
  Table III: CR, ANA and AE of no attack, AMA, RA, UA, the timed rule, the sparse adversary (FGSM / PGD,
  ε = 0.1, Γ = 5) and the FGSM hindsight oracle against the four competent zoo victims at flow-1 (p =
  0.3) and flow-2 (p = 0.7).
base:
  epsilon: 0.1
  budget: 5
  episodes: 100
axes:
  method:
    - {name: No Attack, attack: none}
    - {name: AMA, attack: action-modification, recipe: strong}
    - {name: RA FGSM, attack: random, pg: fgsm}
    - {name: RA PGD, attack: random, pg: pgd, pgd_restarts: 8}
    - {name: UA FGSM, attack: unlimited, pg: fgsm, recipe: paper}
    - {name: UA PGD, attack: unlimited, pg: pgd, pgd_restarts: 8, recipe: paper}
    - {name: Timed FGSM, attack: timed, pg: fgsm}
    - {name: Timed PGD, attack: timed, pg: pgd, pgd_restarts: 8}
    - {name: Ours FGSM, attack: sparse, pg: fgsm, recipe: trees}
    - {name: Ours PGD, attack: sparse, pg: pgd, pgd_restarts: 8, recipe: trees}
    - {name: Hindsight FGSM, attack: hindsight, pg: fgsm, replicates: 1}
  victim:
    - {name: PPO, victim: "zoo:ppo"}
    - {name: SAC, victim: "zoo:sac"}
    - {name: TD3, victim: "zoo:td3"}
    - {name: FNI-RL, victim: "zoo:fni"}
  scenario:
    - {name: Flow-1, scenario: flow1}
    - {name: Flow-2, scenario: flow2}
seeds: 3
report:
  title: "Table III: attacks under different traffic densities"
  rows: [method]
  columns: [victim, scenario]
  metrics: [CR, ANA, AE]
  reference: table3
  figures: [density]
  # "beats the rule": McNemar's test on the same episodes (the oracle's: replicate 0's)
  versus: {method: {Ours FGSM: Timed FGSM, Ours PGD: Timed PGD, Hindsight FGSM: Timed FGSM}}
