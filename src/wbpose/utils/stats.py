"""Summary statistics shared by play and deploy reports."""

from __future__ import annotations

import math

import numpy as np


def percentiles(values) -> dict[str, float]:
    """mean, median and 90th percentile (NaN when there are no values)."""
    if len(values) == 0:
        return {"mean": math.nan, "median": math.nan, "p90": math.nan}
    a = np.asarray(values, dtype=float)
    return {"mean": float(a.mean()), "median": float(np.median(a)), "p90": float(np.percentile(a, 90))}
