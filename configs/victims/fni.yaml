# The paper's FNI-RL victim (Section V.D, ref. [39]): 12,000 steps, as every victim in the paper.
# The SAC parts keep stable-baselines3's defaults, which are FNI-RL's own (2x256 MLPs, twin critics,
# gamma 0.99, lr 3e-4, tau 0.005); the fear model follows FNI-RL's public code where it fixes a value.
# See robustdrive/victims/fni.py for the equations and where this differs from that code.
algo: fni
timesteps: 12000
hyperparams:
  # Gaussian dynamics models (Δobs + collision logit), FNI-RL's ensemble size and model learning rate.
  ensemble_size: 5
  model_lr: 0.001
  # Each member's two hidden layers (FNI-RL: 256; 128 keeps imagining cheap on a CPU).
  model_hidden: 128
  # Transitions per member per model update (FNI-RL: 64).
  model_batch_size: 64
  # Refit the ensemble every 250 steps with 250 updates (FNI-RL: 500 updates every episode).
  model_train_freq: 250
  model_gradient_steps: 250
  # Imagined steps behind each fear value (FNI-RL: 5); states whose fear enters the actor loss (FNI-RL: 64).
  horizon: 3
  fear_batch_size: 64
  # fear = 0.9·P(collision within the horizon) + 0.1·disagreement (FNI-RL's mix k = 0.9).
  uncertainty_weight: 0.1
  # The Lagrange multiplier beta: starts at 1 (FNI-RL's log beta = 0), its lr is FNI-RL's 1e-4, and it
  # steers the mean fear toward 5% (FNI-RL's 0.5 is on a different fear scale: one batch mean).
  beta_init: 1.0
  beta_lr: 0.0001
  target_fear: 0.05
  # H of the pessimistic collision value -C/(1-gamma), C = (r_max - r_min)/gamma^H - r_max (FNI-RL's cap).
  safe_horizon: 10
