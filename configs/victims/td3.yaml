# The paper's TD3 victim (Section V.D): 12,000 steps with stable-baselines3's defaults.
algo: td3
timesteps: 12000
hyperparams: {}
