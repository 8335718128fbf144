"""Every figure the planner and the robustness study draw (the paper's Fig. 3-10).

``planner``: Fig. 4-8 and one plan; ``robustness``: Fig. 9-10 end to end; ``paper``: Fig. 3 and
``reproduce_all``. The CLI only calls these.
"""
