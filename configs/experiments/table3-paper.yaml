# Table III of the paper: every attack at the traffic densities flow-1 (p = 0.3) and flow-2 (p = 0.7).
name: table3-paper
description: >-
  Table III: CR, ANA and AE of no attack, AMA, RA, UA and the sparse adversary (FGSM / PGD, ε = 0.1,
  Γ = 5) against the four paper-faithful victims at flow-1 (p = 0.3) and flow-2 (p = 0.7).
base:
  recipe: paper
  epsilon: 0.1
  budget: 5
  timesteps: 12000
  episodes: 100
axes:
  method:
    - {name: No Attack, attack: none}
    - {name: AMA, attack: action-modification}
    - {name: RA FGSM, attack: random, pg: fgsm}
    - {name: RA PGD, attack: random, pg: pgd}
    - {name: UA FGSM, attack: unlimited, pg: fgsm}
    - {name: UA PGD, attack: unlimited, pg: pgd}
    - {name: Ours FGSM, attack: sparse, pg: fgsm}
    - {name: Ours PGD, attack: sparse, pg: pgd}
  victim:
    - {name: PPO, victim: "zoo:ppo-paper"}
    - {name: SAC, victim: "zoo:sac-paper"}
    - {name: TD3, victim: "zoo:td3-paper"}
    - {name: FNI-RL, victim: "zoo:fni-paper"}
  scenario:
    - {name: Flow-1, scenario: flow1}
    - {name: Flow-2, scenario: flow2}
seeds: 1
report:
  title: "Table III: attacks under different traffic densities"
  rows: [method]
  columns: [victim, scenario]
  metrics: [CR, ANA, AE]
  reference: table3
  figures: [density]
