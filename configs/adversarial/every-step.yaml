# Baseline "every-step" (ATLA-style): the same loop, fine-tuning under the unlimited attack, a learned
# lure at every step with no budget.
base: default
adversary: {attack: unlimited, recipe: paper, timesteps: 12000}
