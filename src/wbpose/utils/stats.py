"""Summary statistics shared by play and deploy reports."""

from __future__ import annotations

import math

import numpy as np


def json_ready(data):
    """``data`` with NaN (the statistics of no values) as None, so that it is valid JSON."""
    if isinstance(data, dict):
        return {k: json_ready(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [json_ready(v) for v in data]
    return None if isinstance(data, float) and math.isnan(data) else data


def percentiles(values) -> dict[str, float]:
    """mean, median and 90th percentile (NaN when there are no values)."""
    if len(values) == 0:
        return {"mean": math.nan, "median": math.nan, "p90": math.nan}
    a = np.asarray(values, dtype=float)
    return {"mean": float(a.mean()), "median": float(np.median(a)), "p90": float(np.percentile(a, 90))}
