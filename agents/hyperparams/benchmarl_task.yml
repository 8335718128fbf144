# The enclosing env as a BenchMARL task (agents/benchmarl/task.py). Every key other than
# `horizon` is an EnvConfig field passed to the ParallelEnv; the defaults are the paper's scenario.
# `horizon` is also the task's max_steps (episodes are truncated there, never terminated early).
horizon: 2000
n_robots: 5
