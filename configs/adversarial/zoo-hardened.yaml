# The zoo's hardened victims (zoo:ppo-hardened, ...; configs/zoo.yaml): one round of the `timed` rule as
# the training attacker at eps = 0.02, trained and evaluated at that radius. It is the setting in which
# the loop measurably hardens zoo:ppo (the rule's CR at 0.02 halves at a clean-SR cost of 0.02); at
# eps = 0.1 no setting measured hardens a victim, so these are hardened at 0.02 only
# (docs/adversarial-training.md).
base: timed
epsilon: 0.02
rounds: 1
# The shipped zoo:*-hardened were built at this cadence and with FNI's every-step updates, before the
# defaults became 2,048 and two steps.
regulariser: {every: 512}
finetune: {fni: {train_freq: 1}}
