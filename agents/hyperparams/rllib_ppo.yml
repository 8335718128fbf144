# RLlib PPO / MAPPO (enclose train --engine rllib): the settings of ppo.yml (the SB3 run) in RLlib's
# names. Time steps count robot slots: one env step of n_robots robots is n_robots time steps.
env:                      # enclose_env.config.EnvConfig fields
  target: random          # seeded smooth random targets (speed 0.3-0.8 m/s, curvature <= pi/20 1/m)
  horizon: 1000           # 100 s episodes
  init_position_noise: 0.3   # m: start off the slots, so recovery is in the data
  init_heading_noise: 0.1    # rad
n_envs: 16                # envs per env runner: 16 x 5 robots = 80 rows per module forward
num_env_runners: 0        # 0: sample in the training process (no Ray actors); >= 1: Ray actors
runner: batched           # batched (one core call per step) | pettingzoo (RLlib's multi-agent runner, ppo only)
model:
  hidden: [128, 128]      # actor
  vf_hidden: [128, 128]   # critic (MAPPO: on own observation + the env's state)
  activation: tanh
  log_std_init: -1.0
  time_masked: true       # the actor does not see time_fraction (episode-length independent)
training:
  train_batch_size: 10240 # 128 steps x 16 envs x 5 robots, as ppo.yml's rollout
  minibatch_size: 2048
  num_epochs: 5
  lr: 3.0e-4
  gamma: 0.99
  lambda: 0.95
  clip_param: 0.2
  vf_clip_param: 100.0
  entropy_coeff: 0.0
  grad_clip: 0.5
  use_kl_loss: false      # SB3's PPO has no KL penalty
