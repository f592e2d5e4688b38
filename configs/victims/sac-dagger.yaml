# A competent SAC victim (issue 3): SAC from scratch converges to "always go" here (SUMO-NOTES.md), so its
# actor starts as a DAgger clone of the scripted gap driver on LeftTurn-v2 (see ppo-dagger.yaml for the
# expert's settings); the squashed mean of SB3's SAC actor is what is fitted.
algo: sac
env: robustdrive/LeftTurn-v2
timesteps: 0
hyperparams:
  policy_kwargs:
    net_arch: [256, 256, 256]
    activation_fn: ReLU
imitation:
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
  final_gradient_steps: 60000
  brake_weight: 2.0
  check_episodes: 30
