"""Every figure the planner and the robustness study draw (the paper's Fig. 3-10).

``planner``: Fig. 4-8 and one plan; ``robustness``: Fig. 9-10 end to end; ``paper``: Fig. 3 and
``reproduce_all``; ``scenarios``: the obstacle scenarios (beyond the paper). The CLI only calls these.
"""
