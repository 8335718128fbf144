"""Learned agents: SB3 training with warm start (``agents.sb3``), the model format (``agents.models``),
the learned-versus-planned evaluation (``agents.evaluation``), the study (``agents.study``), the
evasive target's training (``agents.evader``) and the optional engines (``agents.rllib``,
``agents.benchmarl``, ``agents.tune``)."""
