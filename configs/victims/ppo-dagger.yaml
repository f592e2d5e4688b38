# A competent PPO victim (issue 3): plain PPO never learns to yield here (it converges to "always go",
# SUMO-NOTES.md), so it starts as a DAgger clone of the scripted gap driver, on the observation that shows
# two oncoming cars a lane (LeftTurn-v2); then PPO fine-tunes it.
algo: ppo
env: robustdrive/LeftTurn-v2
# PPO then fine-tunes the clone on the paper's reward: 8,192 steps with the actor frozen (the value
# function learns the clone's returns), then 32,768 with a low learning rate and clipping.
timesteps: 40960
freeze_actor_steps: 8192
hyperparams:
  n_steps: 2048
  batch_size: 256
  learning_rate: 0.0001
  n_epochs: 5
  clip_range: 0.1
  ent_coef: 0.0
  policy_kwargs:
    net_arch: [256, 256, 256]
    activation_fn: ReLU
    # A narrow exploration noise keeps the clone's behaviour while PPO fine-tunes it.
    log_std_init: -1.5
imitation:
  # The expert reads only the observation, so the clone can match it exactly and any nearby observation
  # can be labelled (augment: 20 jittered copies of each visited state). It keeps a braking reserve (plans
  # to stop at 40% of full braking) so that a late decision of the clone is still recoverable, slows down
  # to meet a later gap (plan_ahead), plans to stop 3 m short of the conflict area and holds there with
  # full braking (hold_distance) instead of creeping: clones that crept ended up in the oncoming lanes.
  privileged: false
  margin: 0.3
  brake_fraction: 0.4
  plan_ahead: true
  stop_buffer: 3.0
  hold_distance: 5.0
  augment: 20
  rounds: 8
  episodes_per_round: 60
  gradient_steps: 8000
  # The last round's refit, on all ~330k labels, runs 60,000 steps (the earlier rounds only steer the
  # rollouts). In a fit study on fixed labels, two layers and 8,000 steps left 8.6% of the labels off by
  # more than 0.3; three layers and 60,000 steps on 7x the labels, 2.8% (and 3.2% on held-out states).
  final_gradient_steps: 60000
  brake_weight: 2.0
  check_episodes: 30
