# The paper's PPO victim (Section V.D): 12,000 steps, batch 256, lr 1e-3, 15 epochs; the rest SB3 defaults.
algo: ppo
timesteps: 12000
hyperparams:
  batch_size: 256
  learning_rate: 0.001
  n_epochs: 15
