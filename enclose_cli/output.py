"""What the commands print: JSON without float noise, robots numbered as the paper numbers them."""

from __future__ import annotations

import json
from typing import Any

from enclose_env.io.episode import jsonable

#: significant digits kept in printed JSON: every figure we compute is far less accurate than that,
#: and 1e-10 relative is below any tolerance a user compares with
JSON_DIGITS = 10


def round_floats(x: Any, digits: int | None = JSON_DIGITS) -> Any:
    """``x`` with every float rounded to ``digits`` significant digits (-35.99999999999999 -> -36.0;
    None keeps every digit), numpy scalars and arrays turned into Python numbers and lists, non-finite
    floats into None (:func:`enclose_env.io.episode.jsonable`)."""
    return jsonable(x, digits)


def json_line(record: Any, digits: int | None = JSON_DIGITS) -> str:
    """One line of strict JSON (no NaN or Infinity) with floats rounded as :func:`round_floats`."""
    return json.dumps(round_floats(record, digits), allow_nan=False, separators=(",", ":"))
