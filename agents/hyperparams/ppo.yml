# PPO on the parameter-sharing VecEnv (rl-zoo style). Time steps count agent slots: one vector step
# is n_envs * n_robots = 80 time steps.
algo: ppo
env:                      # enclose_env.config.EnvConfig fields
  target: random          # seeded smooth random targets (speed 0.3-0.8 m/s, curvature <= pi/20 1/m)
  horizon: 1000           # 100 s episodes
  init_position_noise: 0.3   # m: start off the slots, so recovery is in the data
  init_heading_noise: 0.1    # rad
reward_scale: 0.05         # every reward weight x 0.05 in training: returns of order 10, not 1000 (see docs/agents.md)
n_envs: 16
policy: MlpPolicy
time_masked: true         # the policy does not see time_fraction (episode-length independent)
policy_kwargs:
  net_arch: {pi: [128, 128], vf: [128, 128]}
  activation_fn: tanh
  log_std_init: -1.0
algo_kwargs:
  n_steps: 128            # 10240 samples per rollout
  batch_size: 2048
  n_epochs: 5
  learning_rate: 3.0e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
checkpoint_freq: 200000
bc:                       # behaviour cloning (used with --warm-start expert:<strategy>)
  n_envs: 16
  steps: 1000             # vector steps of demonstrations: one full episode, 1000 * 80 = 80k samples
  heldout_steps: 200
  epochs: 30
  batch_size: 512
  learning_rate: 1.0e-3
  log_std: -2.0           # start the fine-tuning close to the cloned behaviour
  value_pretrain: true
dagger:                   # with --dagger
  iterations: 4
  steps: 1000
  expert_probability0: 0.5
  decay: 0.5
  epochs: 10              # BC epochs per DAgger retraining on the aggregate
finetune:                 # replaces algo_kwargs entries when warm-started (RL from a cloned policy)
  learning_rate: 1.0e-4
  target_kl: 0.02
  critic_warmup_rollouts: 30   # actor frozen for the first 30 updates: the critic catches up first
  bc_steps: 10                 # after each update, 10 BC minibatch steps on the expert data ...
  bc_batch_size: 512
  bc_learning_rate: 3.0e-4     # ... at this learning rate, times bc_decay^update
  bc_decay: 1.0                # a constant anchor (with decay < 1 the 10M-step run drifted away, see README)
validation:               # best_model.zip by the mean return on 8 fixed validation episodes (not the bank)
  n_envs: 8
  freq: 500000
