# A competent FNI-style victim (issue 3): FNI from scratch learned to wait (fni-paper: 97% timeouts), and an
# imitated actor fine-tuned by plain FNI crashed within 2k steps of unfreezing (SR 0.85 -> 0.00, CR 0.70).
# So the actor starts as a DAgger clone of the scripted gap driver on LeftTurn-v2 (the expert of
# ppo-dagger.yaml) and the fine-tune keeps TD3+BC's behaviour term on DAgger's labels: the critics, the
# dynamics ensemble, the fear and β all learn, and the actor stays near the clone instead of climbing the
# critic's extrapolation. The paper's reward is the RL reward.
algo: fni
env: robustdrive/LeftTurn-v2
timesteps: 12000
# The critics first learn the clone's values (see training.VictimConfig.freeze_actor_steps).
freeze_actor_steps: 2000
hyperparams:
  policy_kwargs:
    net_arch: [256, 256, 256]
    activation_fn: ReLU
  # 1/α in TD3+BC's terms; their α = 2.5 (0.4) let an earlier 2x256 clone slip from SR 0.78 to 0.71.
  bc_weight: 1.0
  # The fear model and the multiplier as in configs/victims/fni.yaml.
  ensemble_size: 5
  model_lr: 0.001
  model_hidden: 128
  model_batch_size: 64
  model_train_freq: 250
  model_gradient_steps: 250
  horizon: 3
  fear_batch_size: 64
  uncertainty_weight: 0.1
  beta_init: 1.0
  beta_lr: 0.0001
  target_fear: 0.05
  safe_horizon: 10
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
