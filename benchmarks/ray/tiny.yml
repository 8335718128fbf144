# A tiny PPO setting for the sweep tests: seconds per trial on one core.
algo: ppo
env:
  target: random
  horizon: 20
n_envs: 2
policy: MlpPolicy
time_masked: true
policy_kwargs:
  net_arch: {pi: [16], vf: [16]}
algo_kwargs:
  n_steps: 16
  batch_size: 64
  n_epochs: 1
checkpoint_freq: 160
validation:
  n_envs: 2
