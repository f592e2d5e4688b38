# Baseline "noise": the same loop, fine-tuning under random ε-bounded perturbations (RA: a random lure
# every step through the same PGD, no budget) instead of the adversary's critical moments.
base: default
adversary: {attack: random}
