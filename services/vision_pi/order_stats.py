"""Order statistics of small 1-D arrays by a partition (nearest rank below, and the
median): the same values as numpy's at a fraction of its per-call cost on the few dozen
values the detector handles at a time."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def _quantile(values: FloatArray, q: float) -> float:
    """The ``q`` quantile (0-1) of a 1-D array by the nearest rank below (a partition:
    np.percentile and np.median cost ~10x more on the few dozen values used here)."""
    n = int(values.size)
    if n == 0:
        return math.nan
    k = min(n - 1, max(0, int(q * (n - 1) + 0.5)))
    return float(np.partition(values, k)[k])


def _median(values: FloatArray) -> float:
    """np.median of a 1-D array (the mean of the two middle values for an even count),
    by a partition: the same value at a fraction of np.median's per-call cost."""
    n = int(values.size)
    if n == 0:
        return math.nan
    k = n // 2
    if n % 2:
        return float(np.partition(values, k)[k])
    part = np.partition(values, (k - 1, k))
    return 0.5 * (float(part[k - 1]) + float(part[k]))
