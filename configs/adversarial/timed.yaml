# The `timed` rule (strike whenever the victim brakes, lure full throttle) as the training attacker:
# no adversary to train, the critical moments a known attacker finds. With --epsilon 0.02 this is the
# setting in which the loop measurably hardens zoo:ppo (docs/adversarial-training.md).
base: default
adversary: {attack: timed}
