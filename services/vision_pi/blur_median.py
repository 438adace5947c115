"""The limb's blur chosen by most rays, not by the worst-fitted ones (session 9, `blursel`).

The step + ramp search (:func:`skyhold.vision_pi.step_ramp.step_ramp_edges`) fits every
ray's profile at each trial blur and used to keep the blur of least residual summed over
the rays. The PSF is one for the whole limb (a directional one is resolved separately),
but the rays are not equally well described by a blurred step over a linear ramp: where a
mare lies within a blur width of the limb (a cap seen edge-on: a dark band 0-3 px inside
it) the profile falls, then rises inward again, and no blur fits it. Such a ray's
residual is large at every blur and, with the noise, changes with the blur by more than a
well-described ray's does, so a few of them choose the sum's minimum: 1.38 px chosen for
a 1.85 px PSF on a 45 deg gibbous Moon at r = 40 px (2.02 px on the same noise without
its maria; the median ray's best 1.72), the limb points then all 0.6-1.2 px outward and
the centre 0.97 px off (0.38 px at the median's blur).

Here each ray's residual is taken relative to its own least over the blurs (how much
worse than its best each blur fits it: scale-free, so a bright ray and a mare ray weigh
alike; a blur at which the ray's fit failed counts as infinitely worse), and the blur
whose median over the rays is least is chosen: the blur most rays fit nearly best, which
rays of one kind cannot move while they are fewer than half. It is the trial grid's
blur (a parabola through the median costs refining it between the trial blurs was
tried: worse on the suites, docs/vision.md).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: fewer rays fitted than this: no median choice (the caller's own rule stands)
MIN_RAYS = 8


def median_relative_costs(
    sse: NDArray[np.float64], ok: NDArray[np.bool_]
) -> NDArray[np.float64] | None:
    """Per trial blur (S,): the median over rays of each ray's residual sum of squares
    (N, S) over its least over the blurs (inf where the ray's fit failed, ``ok`` (N, S)
    False; rays fitted at no blur left out); None when fewer than :data:`MIN_RAYS` rays
    were fitted at any blur."""
    fitted = ok.any(axis=1)
    if int(fitted.sum()) < MIN_RAYS or sse.shape[1] == 0:
        return None
    s = np.where(ok, sse, np.inf)[fitted]
    least = np.maximum(s.min(axis=1, keepdims=True), 1e-12)
    return np.asarray(np.median(s / least, axis=0), dtype=np.float64)


def median_blur(sse: NDArray[np.float64], ok: NDArray[np.bool_]) -> int | None:
    """The index of the trial blur most rays fit best (least
    :func:`median_relative_costs`); ``sse`` and ``ok`` (N, S) as the search's. None: too
    few rays fitted, or no blur that most rays fit."""
    cost = median_relative_costs(sse, ok)
    if cost is None or not np.isfinite(cost).any():
        return None
    return int(np.argmin(cost))
