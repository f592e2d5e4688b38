# Baseline "consistency-only" (SA-PPO-style): no adversary; the consistency term on every visited state,
# δ a PGD toward the action bound farther from the victim's action.
base: default
adversary: {attack: none}
regulariser: {consistency_on: all}
