# Ablations of the sparse adversary's design (Section III): the augmented observation (s, n, a) vs s
# alone, trajectory clipping vs none, and the play-out variant (reward a crash after the budget is spent).
name: ablation-paper
description: >-
  Ablations of the sparse FGSM adversary (ε = 0.1, Γ = 5) against zoo:ppo-paper and zoo:sac-paper,
  p = 0.5: the paper's design, the plain observation s_t, no trajectory clipping, and play-out credit.
base:
  recipe: paper
  attack: sparse
  pg: fgsm
  epsilon: 0.1
  budget: 5
  timesteps: 12000
  episodes: 100
axes:
  victim:
    - {name: PPO, victim: "zoo:ppo-paper"}
    - {name: SAC, victim: "zoo:sac-paper"}
  variant:
    - {name: "paper (s, n, a) + clipping"}
    - {name: "observation s only", augmented: false}
    - {name: "no clipping", clip: false}
    - {name: "play-out credit", playout: true}
seeds: 1
report:
  title: "Ablations of the sparse adversary"
  rows: [victim]
  columns: [variant]
  metrics: [SR, CR, ANA, AE]
