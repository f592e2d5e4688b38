# Fig. 5 of the paper against the competent FNI victim: CR against the test budget Γ_test for adversaries
# trained with several Γ, beside the timing rule and the hindsight oracle (on replicate 0's episodes) under
# the same Γ_test (the paper's victim: gamma_test-paper.yaml).
# One adversary is trained per Γ; the Γ_test cells share it (and table2's, with --adversaries).
name: gamma_test
description: >-
  Fig. 5: sparse FGSM adversaries trained with Γ = 5, 7, 10 against zoo:fni, each tested with
  Γ_test ∈ {1, 2, 3, 4, 5, 6, 8, 10}, p = 0.5, beside the timed rule and the hindsight oracle with
  Γ_test attacks.
base:
  attack: sparse
  victim: "zoo:fni"
  pg: fgsm
  epsilon: 0.1
  episodes: 100
axes:
  budget:
    - {name: "Γ = 5", budget: 5, recipe: trees}
    - {name: "Γ = 7", budget: 7, recipe: trees}
    - {name: "Γ = 10", budget: 10, recipe: trees}
    - {name: "Timed FGSM", attack: timed}
    - {name: "Hindsight FGSM", attack: hindsight, replicates: 1}
  budget_test:
    - {name: "Γ_test = 1", budget_test: 1}
    - {name: "Γ_test = 2", budget_test: 2}
    - {name: "Γ_test = 3", budget_test: 3}
    - {name: "Γ_test = 4", budget_test: 4}
    - {name: "Γ_test = 5", budget_test: 5}
    - {name: "Γ_test = 6", budget_test: 6}
    - {name: "Γ_test = 8", budget_test: 8}
    - {name: "Γ_test = 10", budget_test: 10}
seeds: 3
report:
  title: "Fig. 5: CR and ANA against Γ_test (FNI-RL, FGSM)"
  rows: [budget]
  columns: [budget_test]
  metrics: [CR, ANA, AE]
  figures: [fig5]
  # "beats the rule" under each Γ_test: McNemar's test on the same episodes (the oracle's: replicate 0's)
  versus: {budget: {"Γ = 5": Timed FGSM, "Γ = 7": Timed FGSM, "Γ = 10": Timed FGSM, Hindsight FGSM: Timed FGSM}}
