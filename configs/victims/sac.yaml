# The paper's SAC victim (Section V.D): 12,000 steps with stable-baselines3's defaults.
algo: sac
timesteps: 12000
hyperparams: {}
