"""Weights of a full disc's limb points by their step heights (pure).

A limb point's edge position, fitted to a blurred step of height ``a`` over noise of
sigma ``n`` (DN), has a standard error proportional to ``n / a``: its inverse-variance
weight goes as ``a^2``. At full phase the shading is the same all round the limb, so
the highlands' step is one height everywhere; only an albedo or transmission change
within the profile's window lowers it. A dark mare at or just inside the limb does,
and it also moves the step + ramp edge: its own boundary, inside the limb by less
than the blur, merges with the limb's step (measured at 640x480, r = 20 px, 2.8 px
blur: rays at 0.25-0.7 of the highlands' height lie 0.2-1.0 px outside the true limb,
rays at the full height 0.4 px inside it, uniformly). Weighting each point by its
squared height is the inverse-variance weight and takes these points down with it.

Heights above the highlands' level are noise (nothing on a full Moon is brighter than
its highlands): the reference is the upper quartile of the heights (maria reach up to
half the limb, at 0.45-0.6 of the highlands' albedo) and a height above it counts as
the reference, not more.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: the heights' quantile taken as the highlands' step (maria cover less of the limb)
HIGHLAND_QUANTILE = 0.75


def limb_weights(heights: FloatArray) -> FloatArray | None:
    """Per limb point, (min(a, a_ref) / a_ref)^2 for its step height ``a`` (DN) and
    the highlands' ``a_ref`` (the heights' upper quartile); None when fewer than 8
    points or no positive reference (then the points are equals)."""
    h = np.asarray(heights, dtype=np.float64)
    n = int(h.size)
    if n < 8:
        return None
    k = min(n - 1, int(HIGHLAND_QUANTILE * (n - 1) + 0.5))  # nearest rank (a partition:
    ref = float(np.partition(h, k)[k])  # np.quantile costs ~10x more on ~100 values)
    if not ref > 0:
        return None
    q = np.minimum(np.maximum(h * (1.0 / ref), 0.0), 1.0)
    q *= q
    return q
