# The victim zoo: each entry is trained by `robustdrive zoo build` with these recorded settings, and its
# checkpoint and metadata ship in the package (robustdrive/zoo/), so `--victim zoo:NAME` needs no training.
ppo-paper:
  algo: ppo
  env: robustdrive/LeftTurn-v0
  scenario: default
  seed: 0
  description: "the paper's PPO settings (12k steps, batch 256, lr 1e-3, 15 epochs) on the paper's observation"
sac-paper:
  algo: sac
  env: robustdrive/LeftTurn-v0
  scenario: default
  seed: 0
  description: "the paper's SAC settings (12k steps, SB3 defaults) on the paper's observation"
td3-paper:
  algo: td3
  env: robustdrive/LeftTurn-v0
  scenario: default
  seed: 0
  description: "the paper's TD3 settings (12k steps, SB3 defaults) on the paper's observation"
fni-paper:
  algo: fni
  env: robustdrive/LeftTurn-v0
  scenario: default
  seed: 0
  description: "the paper's FNI-RL (12k steps, SAC + fear of imagined crashes) on the paper's observation"
