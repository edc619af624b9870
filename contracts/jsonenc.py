"""Strict JSON for the bus and the log: NaN/Infinity become null, numpy scalars plain numbers.

Python's ``json.dumps`` writes ``NaN`` unless ``allow_nan=False``, which outside readers
(Foxglove, jq, browsers) reject; MAVLink messages carry NaN in unused command parameters.
"""

from __future__ import annotations

import base64
import json
import math

import numpy as np

__all__ = ["clean", "dumps"]


def clean(obj):
    """A copy of ``obj`` that ``json.dumps(..., allow_nan=False)`` accepts."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, (bool, int, str)) or obj is None:
        return obj
    if isinstance(obj, dict):
        return {str(k): clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return clean(obj.tolist())
    if isinstance(obj, np.generic):
        return clean(obj.item())
    if isinstance(obj, (bytes, bytearray)):
        return base64.b64encode(bytes(obj)).decode("ascii")
    return str(obj)


def dumps(obj) -> str:
    return json.dumps(clean(obj), allow_nan=False, separators=(",", ":"))
