# SAC on the parameter-sharing VecEnv (rl-zoo style). One vector step = n_envs * n_robots time steps.
algo: sac
env:
  target: random
  horizon: 1000
  init_position_noise: 0.3
  init_heading_noise: 0.1
n_envs: 4
policy: MlpPolicy
time_masked: true
policy_kwargs:
  net_arch: [128, 128]
  activation_fn: relu
algo_kwargs:
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  learning_rate: 3.0e-4
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 2
  ent_coef: auto
checkpoint_freq: 100000
bc:
  n_envs: 16
  steps: 500
  heldout_steps: 100
  epochs: 30
  batch_size: 512
  learning_rate: 1.0e-3
dagger:
  iterations: 3
  steps: 200
  expert_probability0: 0.5
  decay: 0.5
validation:
  n_envs: 8
  freq: 100000
