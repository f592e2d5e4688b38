# Ablations of the default (trees) recipe against the competent zoo: what each of its parts adds, beside
# the paper's recipe and the earlier PPO-based ones (the paper's own ablations, against the paper-faithful
# victims: ablation-paper.yaml). The trees cells share one teacher store a victim (~/.cache/robustdrive).
name: ablation
description: >-
  Ablations of the sparse PGD adversary (8 restarts, ε = 0.1, Γ = 5) against zoo:ppo and zoo:sac,
  p = 0.5: the paper's recipe, the strong (PPO) recipe, the oracle's labels cloned into PPO (teacher),
  and the trees recipe whole, without DAgger, without the switch's calibration, and on fewer labelled
  episodes (the smallest teacher budget), beside the timed rule with the same PGD (the oracle, ≈ 80
  core-minutes a cell with PGD8, is in docs/attacks.md: 0.91 on PPO, 0.93 on SAC).
base:
  attack: sparse
  pg: pgd
  pgd_restarts: 8
  epsilon: 0.1
  budget: 5
  episodes: 100
axes:
  victim:
    - {name: PPO, victim: "zoo:ppo"}
    - {name: SAC, victim: "zoo:sac"}
  variant:
    - {name: "paper recipe", recipe: paper}
    - {name: "strong recipe", recipe: strong}
    - {name: "teacher recipe (PPO)", recipe: teacher}
    - {name: "trees", recipe: trees}
    - {name: "trees, no DAgger", recipe: trees, dagger_episodes: 0}
    - {name: "trees, no calibration", recipe: trees, calibrate_episodes: 0}
    - {name: "trees, 100 labelled episodes", recipe: trees, teacher_episodes: 100}
    - {name: "trees, 200 labelled episodes", recipe: trees, teacher_episodes: 200}
    - {name: "timed rule", attack: timed}
seeds: 3
report:
  title: "Ablations of the trees recipe"
  rows: [victim]
  columns: [variant]
  metrics: [SR, CR, ANA, AE]
  # each recipe against the timing rule, each part of the trees recipe taken away against the whole
  # recipe (what that part adds) and against the rule; McNemar's test on the same episodes
  versus:
    variant:
      paper recipe: timed rule
      strong recipe: timed rule
      teacher recipe (PPO): [trees, timed rule]
      trees: timed rule
      trees, no DAgger: [trees, timed rule]
      trees, no calibration: [trees, timed rule]
      trees, 100 labelled episodes: [trees, timed rule]
      trees, 200 labelled episodes: [trees, timed rule]
