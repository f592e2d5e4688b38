# Table II and Fig. 4 of the paper against the competent FNI victim: sparse adversaries trained with
# budgets Γ = 5..10 against it with FGSM, each tested with Γ_test = Γ, beside the timing rule under the
# same budget and the hindsight oracle (on replicate 0's episodes only: it learns nothing, and its
# replays cost ≈ 15 core-minutes a cell at Γ = 5, more as Γ grows). The paper's victim: table2-paper.yaml.
name: table2
description: >-
  Table II: CR and ANA of sparse FGSM adversaries trained (and tested) with Γ = 5..10 against
  zoo:fni, p = 0.5, with the timed rule and the hindsight oracle under the same budget, and as a figure
  against Γ (Fig. 4's training reward curves are PPO's: the trees recipe has none).
base:
  attack: sparse
  victim: "zoo:fni"
  pg: fgsm
  epsilon: 0.1
  episodes: 100
axes:
  budget:
    - {name: "Γ = 5", budget: 5}
    - {name: "Γ = 6", budget: 6}
    - {name: "Γ = 7", budget: 7}
    - {name: "Γ = 8", budget: 8}
    - {name: "Γ = 9", budget: 9}
    - {name: "Γ = 10", budget: 10}
  method:
    - {name: Ours FGSM, recipe: trees}
    - {name: Timed FGSM, attack: timed}
    - {name: Hindsight FGSM, attack: hindsight, replicates: 1}
seeds: 3
report:
  title: "Table II: CR and ANA of adversaries trained with budget Γ (FNI-RL, FGSM)"
  rows: [budget]
  columns: [method]
  metrics: [CR, ANA, AE]
  reference: table2
  figures: [budget]
  # "beats the rule": McNemar's test on the same episodes (the oracle's: replicate 0's)
  versus: {method: {Ours FGSM: Timed FGSM, Hindsight FGSM: Timed FGSM}}
