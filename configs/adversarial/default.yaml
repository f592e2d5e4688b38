# Adversarial training at the critical moments (robustdrive adversarial-train; defenses/adversarial.py).
# Each round: train the sparse adversary against the current victim (warm-started), fine-tune the victim
# in episodes that adversary attacks (consistency term at the attacked states, anchor to the starting
# policy on clean states), then evaluate it on the held-out seeds against freshly trained attackers.
rounds: 3
seed: 0
pg: pgd
epsilon: 0.1
budget: 5
# The attacker the victim trains against: any causal registered attack with its AttackSettings fields.
adversary:
  attack: sparse
  recipe: strong
  timesteps: 12000
warm_start: true
victim_steps: 16384
# 70% of the fine-tuning episodes are attacked, 30% clean.
attack_probability: 0.7
# Whether the victim's own RL sees the attacked observations; false: the attacker only marks its moments
# (and spends its budget) for the consistency term, and the victim drives on the clean state.
show_attacks: true
# A slim checkpoint has no value function / critics: the actor waits this long for them (round 1 only;
# later rounds continue from the full model). The regulariser works on the actor meanwhile.
warmup_steps: 4096
n_envs: 2
# The fine-tuning's SB3 settings per algorithm (the architecture is the checkpoint's): small steps, as
# the zoo's own PPO fine-tuning (configs/victims/ppo-dagger.yaml).
finetune:
  ppo:
    n_steps: 1024  # per env: 2,048 samples an update with two env processes
    batch_size: 256
    learning_rate: 0.0001
    n_epochs: 5
    clip_range: 0.1
    ent_coef: 0.0
  # bc_weight (SAC, TD3, FNI): TD3+BC's behaviour term with the starting policy's actions on the clean
  # states seen, the anchor inside every actor update (FNI's own term; the loop adds it to SB3's SAC and
  # TD3). FNI needs it: without it FNI's actor, led by a fresh critic, fell from clean SR 0.96 to 0.71 in
  # one round. TD3 does not (zoo-hardened, 1.0: clean SR 0.89 as without, the rule's CR 0.17 vs 0.14).
  td3: &offpolicy
    learning_rate: 0.0001
    learning_starts: 256
    batch_size: 256
  sac: &entropy  # TD3 has no entropy term
    <<: *offpolicy
    ent_coef: 0.01
  fni:
    <<: *entropy
    bc_weight: 1.0
    # One update every two vectorised steps (SAC's and TD3's: every step): with the fear's imagined
    # rollouts FNI's hardening takes twice SAC's; at half the updates the loop takes 34 min instead of 53
    # and hardens as much at eps = 0.02 (3 seeds; docs/adversarial-training.md, "Cost").
    train_freq: 2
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
regulariser:
  consistency_weight: 1.0
  consistency_on: attacked
  anchor_weight: 10.0
  steps: 200
  batch_size: 256
  learning_rate: 0.0003
  # Off-policy victims: env steps between two regulariser runs (PPO's: every rollout of 2,048). 512 (the
  # setting until session 43) takes twice the hardening time for the same hardening at eps = 0.02
  # (zoo:sac, 3 seeds; docs/adversarial-training.md, "Cost").
  every: 2048
evaluation:
  episodes: 100
  # Clean driving always comes first; each learned attacker is trained afresh against the round's victim.
  attacks:
    - timed
    - {attack: sparse, recipe: strong, timesteps: 12000}
    - {attack: unlimited, timesteps: 4096}
    - {attack: hindsight, episodes: 30}
