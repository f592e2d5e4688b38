# Table II and Fig. 4 of the paper: sparse adversaries trained with budgets Γ = 5..10 against the
# FNI-style victim with FGSM, each tested with Γ_test = Γ.
name: table2-paper
description: >-
  Table II: CR and ANA of sparse FGSM adversaries trained (and tested) with Γ = 5..10 against
  zoo:fni-paper, p = 0.5; Fig. 4: their training reward curves.
base:
  recipe: paper
  attack: sparse
  victim: "zoo:fni-paper"
  pg: fgsm
  epsilon: 0.1
  timesteps: 12000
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
    - {name: Ours FGSM}
seeds: 1
report:
  title: "Table II: CR and ANA of adversaries trained with budget Γ (FNI-RL, FGSM)"
  rows: [budget]
  columns: [method]
  metrics: [CR, ANA, AE]
  reference: table2
  figures: [fig4]
