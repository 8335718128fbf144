"""Shared test settings: headless plotting and single-threaded torch/BLAS for a 2-core CI."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
