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
ppo:
  algo: ppo
  config: victims/ppo-dagger.yaml
  env: robustdrive/LeftTurn-v2
  scenario: default
  seed: 0
  description: "competent PPO: DAgger clone of the gap driver on the two-cars-a-lane observation"
sac:
  algo: sac
  config: victims/sac-dagger.yaml
  env: robustdrive/LeftTurn-v2
  scenario: default
  seed: 0
  description: "competent SAC: its actor a DAgger clone of the gap driver on the two-cars-a-lane observation"
td3:
  algo: td3
  config: victims/td3-dagger.yaml
  env: robustdrive/LeftTurn-v2
  scenario: default
  seed: 1
  description: "competent TD3: its actor a DAgger clone of the gap driver on the two-cars-a-lane observation (seed 1: with seed 0 the SAC and TD3 actors start from the same weights)"
fni:
  algo: fni
  config: victims/fni-dagger.yaml
  env: robustdrive/LeftTurn-v2
  scenario: default
  seed: 2
  description: "competent FNI-style agent: a DAgger clone of the gap driver fine-tuned by FNI with a TD3+BC behaviour term, on the two-cars-a-lane observation (seed 2: SAC's seed 0 and TD3's seed 1 taken)"
# Hardened victims: `robustdrive adversarial-train` of the named zoo victim with the entry's config and
# seed; the last round's victim ships. Hardened at eps = 0.02 (configs/adversarial/zoo-hardened.yaml):
# at eps = 0.1 no loop measured hardens these victims (docs/adversarial-training.md).
ppo-hardened:
  algo: ppo
  harden: ppo
  config: zoo-hardened
  seed: 0
  description: "zoo:ppo after one round of adversarial training against the timed rule at eps 0.02 (configs/adversarial/zoo-hardened.yaml)"
sac-hardened:
  algo: sac
  harden: sac
  config: zoo-hardened
  seed: 0
  description: "zoo:sac after one round of adversarial training against the timed rule at eps 0.02 (configs/adversarial/zoo-hardened.yaml)"
td3-hardened:
  algo: td3
  harden: td3
  config: zoo-hardened
  seed: 0
  description: "zoo:td3 after one round of adversarial training against the timed rule at eps 0.02 (configs/adversarial/zoo-hardened.yaml)"
fni-hardened:
  algo: fni
  harden: fni
  config: zoo-hardened
  seed: 0
  description: "zoo:fni after one round of adversarial training against the timed rule at eps 0.02 (configs/adversarial/zoo-hardened.yaml)"
