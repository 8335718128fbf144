# Four tiny trials: two learning rates x two seeds.
algo: ppo
config: tiny.yml
timesteps: 320
seeds: [0, 1]
parameters:
  algo_kwargs.learning_rate: [1.0e-4, 3.0e-4]
metric: return
cpus_per_trial: 1
