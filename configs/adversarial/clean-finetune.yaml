# Baseline "clean fine-tune": the same steps, anchor and evaluation with no perturbation and no
# consistency term, to tell "more training" from "robustness".
base: default
adversary: {attack: none}
regulariser: {consistency_weight: 0.0}
