"""The paper's planner (Sections III-IV), tracking experts and robustness studies."""
