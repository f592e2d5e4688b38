# What white-box access is worth (issue 19): the same attacks with the victim's gradients (PGD), and under
# the paper's own threat model, where the attacker sees only observations and actions: a transfer attack
# from a surrogate distilled from 10,000 victim queries, and a gradient-free search from 100 victim
# queries per attacked step. p = 0.5, eps = 0.1, Gamma = 5, 100 episodes a cell.
#   robustdrive benchmark configs/experiments/blackbox.yaml [--seeds 3] [--workers 2]
name: blackbox
description: >-
  The timed rule and the sparse adversary (strong recipe, trained with the generator it is evaluated
  with) against the competent zoo with white-box PGD-10, PGD-10 on a surrogate distilled from 10,000
  victim queries (transfer), and NES from 100 victim queries per attacked step (p = 0.5, eps 0.1,
  Gamma 5).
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
    - {name: FNI, victim: "zoo:fni"}
  method:
    - {name: No Attack, attack: none}
    - {name: Timed, attack: timed}
    - {name: Ours, attack: sparse, recipe: strong}
  pg:
    - {name: PGD, pg: pgd}
    - {name: Surrogate, pg: surrogate, queries: 10000}
    - {name: Query, pg: query, queries: 100}
exclude:
  - {method: No Attack, pg: [Surrogate, Query]}  # no attack: the generator does not matter
  # The learned adversary trains ~8 min a generator on 2 cores: measured on PPO here; drop this line to
  # train it against every victim.
  - {victim: [SAC, TD3, FNI], method: Ours}
seeds: 1
report:
  title: "White-box against black-box perturbations (competent zoo, p = 0.5, eps 0.1, Gamma 5)"
  rows: [victim]
  columns: [method, pg]
  metrics: [SR, CR, ANA, AE, queries]
