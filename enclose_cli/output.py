"""What the commands print: JSON without float noise, robots numbered as the paper numbers them."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

#: significant digits kept in printed JSON: every figure we compute is far less accurate than that,
#: and 1e-10 relative is below any tolerance a user compares with
JSON_DIGITS = 10


def round_floats(x: Any, digits: int | None = JSON_DIGITS) -> Any:
    """``x`` with every float rounded to ``digits`` significant digits (-35.99999999999999 -> -36.0;
    None keeps every digit), numpy scalars and arrays turned into Python numbers and lists, non-finite
    floats into None."""
    if isinstance(x, dict):
        return {str(k): round_floats(v, digits) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [round_floats(v, digits) for v in x]
    if isinstance(x, np.ndarray):
        return round_floats(x.tolist(), digits)
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        if not math.isfinite(v):
            return None
        return v if digits is None else float(f"{v:.{digits}g}")
    return x


def json_line(record: Any, digits: int | None = JSON_DIGITS) -> str:
    """One line of strict JSON (no NaN or Infinity) with floats rounded as :func:`round_floats`."""
    return json.dumps(round_floats(record, digits), allow_nan=False, separators=(",", ":"))
