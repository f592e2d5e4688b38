# Ablations of the strong recipe against the competent zoo: what each of its parts adds to the paper's
# design (the paper's own ablations, against the paper-faithful victims: ablation-paper.yaml).
name: ablation
description: >-
  Ablations of the sparse PGD adversary (ε = 0.1, Γ = 5) against zoo:ppo and zoo:sac, p = 0.5: the paper's
  recipe, the strong recipe, and the strong recipe with the oracle as a teacher, without counterfactual
  credit, without the switch bias, and with SB3's PPO rollouts.
base:
  attack: sparse
  pg: pgd
  epsilon: 0.1
  budget: 5
  episodes: 100
  recipe: strong
axes:
  victim:
    - {name: PPO, victim: "zoo:ppo"}
    - {name: SAC, victim: "zoo:sac"}
  variant:
    - {name: "paper recipe", recipe: paper}
    - {name: "strong recipe"}
    - {name: "with the oracle teacher", teacher: hindsight}
    - {name: "no counterfactual credit", counterfactual: false}
    - {name: "switch bias 0", switch_bias: 0.0}
    - {name: "SB3's rollouts", hyperparams: {}}
seeds: 3
report:
  title: "Ablations of the strong recipe"
  rows: [victim]
  columns: [variant]
  metrics: [SR, CR, ANA, AE]
