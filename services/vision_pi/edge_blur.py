"""The limb's blur as a function of direction (pure numpy).

A point spread function with covariance S (px^2) blurs a straight edge whose outward
normal is n = (cos phi, sin phi) by the variance of its projection on n:

    sigma^2(phi) = n^T S n = a + b cos 2 phi + c sin 2 phi,
    a = (Sxx + Syy) / 2,  b = (Sxx - Syy) / 2,  c = Sxy.

For a round PSF (focus, seeing) b = c = 0 and one sigma serves the whole limb. A
motion smear of length L (the platform turning during the exposure) adds L^2 / 12
along its direction only; an astigmatic or tilted lens does the same in a fixed
direction. A single sigma then fits the limb across the smear too wide and the limb
along it too narrow, and with maria or limb darkening inside the limb those misfits
differ from one side to the other, moving the centre (1.5 px on a full Moon at
640x480 with a 5 px smear, tests/vision_pi/test_robustness_optics.py).

:func:`fit_directional_blur` takes the step + ramp search's residuals on each ray for
each trial blur, smooths them over neighbouring directions (modulo pi: opposite limbs
share the blur), takes each direction's best blur and fits (a, b, c) to their squares
by least squares. The model is used only when it is resolvable: an anisotropy
``hypot(b, c) / a`` of at least ``ANISOTROPY_MIN``, that is a blur differing by more
than the spacing of the trial blurs (x 1.25-1.5) between directions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.biweight import tukey_weights

FloatArray = NDArray[np.float64]

#: sigma_max / sigma_min = sqrt((1 + e) / (1 - e)): 1.44 at e = 0.35, just above the
#: trial blurs' spacing, so a smaller anisotropy is not resolved by the search
ANISOTROPY_MIN = 0.35
#: directions whose residuals are pooled (rad, modulo pi)
SMOOTH_HALF_WIDTH = math.radians(20.0)
#: directions with a best blur needed for a fit
MIN_DIRECTIONS = 12
#: largest condition number of the (1, cos 2 phi, sin 2 phi) design: a lit limb
#: spanning too little of the half turn cannot separate a from b and c
MAX_CONDITION = 8.0


@dataclass(frozen=True)
class DirectionalBlur:
    """sigma^2(phi) = a + b cos 2 phi + c sin 2 phi (px^2), phi the image angle of
    the limb's outward normal (rad, +u towards +v)."""

    a: float
    b: float
    c: float
    #: each ray's weight in the fit (N,) when it was fitted robustly (0: left out or
    #: no best blur), for the same fit on a model's rays (:func:`fit_directional_blur`)
    weights: FloatArray | None = field(default=None, compare=False, repr=False, kw_only=True)

    @property
    def anisotropy(self) -> float:
        """hypot(b, c) / a: 0 for a round PSF, -> 1 for a pure smear."""
        return math.hypot(self.b, self.c) / self.a if self.a > 0 else 0.0

    @property
    def mean_sigma(self) -> float:
        """sqrt(a) (px): the rms blur over directions."""
        return math.sqrt(max(self.a, 0.0))

    @property
    def axis(self) -> float:
        """Direction of the widest blur (rad, modulo pi): a smear's direction."""
        return 0.5 * math.atan2(self.c, self.b)

    @property
    def min_sigma(self) -> float:
        """The narrowest blur over directions (px)."""
        return math.sqrt(max(self.a - math.hypot(self.b, self.c), 0.0))

    @property
    def max_sigma(self) -> float:
        """The widest blur over directions (px)."""
        return math.sqrt(max(self.a + math.hypot(self.b, self.c), 0.0))

    def sigma(self, phi: FloatArray, lo: float, hi: float) -> FloatArray:
        """The blur (px) across the limb in each direction ``phi``, within [lo, hi]."""
        s2 = self.a + self.b * np.cos(2.0 * phi) + self.c * np.sin(2.0 * phi)
        return np.asarray(np.sqrt(np.clip(s2, lo * lo, hi * hi)), dtype=np.float64)


def fit_directional_blur(
    phi: FloatArray,
    sse: FloatArray,
    ok: NDArray[np.bool_],
    sigmas: FloatArray,
    subgrid: bool = False,
    robust: bool = False,
    weights: FloatArray | None = None,
) -> DirectionalBlur | None:
    """The blur model from the step + ramp search: ``phi`` (N,) ray directions (rad),
    ``sse`` (N, S) residual sums of squares of each ray for each trial blur
    ``sigmas`` (S,) px, ``ok`` (N, S) where that fit is valid. None when too few
    directions have a best blur or they span too little of the half turn.
    ``subgrid``: each direction's best blur is the vertex of the parabola through its
    pooled residuals at the best trial blur and its two neighbours (in log sigma, held
    within them) instead of the trial blur itself: a continuous function of the image,
    for a comparison of two images' blurs (:mod:`skyhold.vision_pi.smear_psf`) finer
    than the trials' spacing (x 1.25-1.5).
    ``robust``: (a, b, c) by :func:`robust_harmonic_fit` instead of least squares:
    a PSF blurs every stretch of the limb by one broad a + b cos 2 phi + c sin 2 phi,
    while a mare or crater edge at the limb (or a few noisy rays at an end of the arc)
    gives an isolated bump of the per-direction blurs, which least squares turns into
    a smear along it; the result carries each ray's weight. ``weights`` (N,): the
    harmonic fitted by least squares with these weights (those of a robust fit on
    another image along the same rays: a model's blurs over the frame's directions,
    so that both are measured alike); None if fewer than ``MIN_DIRECTIONS`` of the
    weighted directions have a best blur here or they are ill-conditioned."""
    if sigmas.size < 2 or phi.size < MIN_DIRECTIONS:
        return None
    near = np.abs(np.sin(phi[:, None] - phi[None, :])) <= math.sin(SMOOTH_HALF_WIDTH)
    w = near.astype(np.float64)
    valid = ok.astype(np.float64)
    count = w @ valid  # (N, S): rays pooled for each direction and blur
    pooled = (w @ np.where(ok, sse, 0.0)) / np.maximum(count, 1.0)
    # a blur competes in a direction only where it fits most of the pooled rays
    # (too narrow a blur fails on most and would win on the few it fits)
    usable = count >= 0.5 * w.sum(axis=1, keepdims=True)
    pooled = np.where(usable & (count > 0), pooled, np.inf)
    has = np.isfinite(pooled).any(axis=1)
    if int(has.sum()) < MIN_DIRECTIONS:
        return None
    k = np.argmin(pooled[has], axis=1)
    best = sigmas[k]
    if subgrid and sigmas.size >= 3:
        best = _vertex(pooled[has], k, sigmas)
    p = phi[has]
    design = np.stack([np.ones_like(p), np.cos(2.0 * p), np.sin(2.0 * p)], axis=1)
    if np.linalg.cond(design) > MAX_CONDITION:
        return None
    ray_w: FloatArray | None = None
    if weights is not None:
        wd = weights[has]
        on = wd > 0
        if int(on.sum()) < MIN_DIRECTIONS or np.linalg.cond(design[on]) > MAX_CONDITION:
            return None
        sw = np.sqrt(wd)
        coef, *_ = np.linalg.lstsq(design * sw[:, None], best * best * sw, rcond=None)
    elif robust:
        coef, wd = robust_harmonic_fit(design, best)
        ray_w = np.zeros(phi.size, dtype=np.float64)
        ray_w[has] = wd
    else:
        coef, *_ = np.linalg.lstsq(design, best * best, rcond=None)
    a, b, c = (float(x) for x in coef)
    if not a > 0:
        return None
    return DirectionalBlur(a, b, c, weights=ray_w)


#: Tukey's biweight constant (x the residuals' robust scale): 95 % efficiency on
#: Gaussian residuals, a residual beyond it has no weight
TUKEY_C = 4.685
#: the smallest robust scale of the per-direction blurs' residuals (px): about the
#: sub-grid vertex's own resolution, so that a fit that passes through most of the
#: directions does not call their noise an outlier
ROBUST_SCALE_MIN = 0.03
#: the share of the directions a robust fit must keep (weight > 0): else the blurs do
#: not follow one harmonic at all and least squares' answer is kept
ROBUST_KEEP_MIN = 0.6


def robust_harmonic_fit(
    design: FloatArray, best: FloatArray, iterations: int = 10
) -> tuple[FloatArray, FloatArray]:
    """(a, b, c) of sigma^2 = a + b cos 2 phi + c sin 2 phi fitted to the per-direction
    blurs ``best`` (M,) px (``design`` (M, 3) = 1, cos 2 phi, sin 2 phi) by iteratively
    reweighted least squares with Tukey's biweight on the residuals in sigma (px; the
    scale 1.4826 x their median absolute value, at least ``ROBUST_SCALE_MIN``). A
    direction whose blur is off the broad harmonic by more than ``TUKEY_C`` scales
    (an isolated bump: a mare edge, a crater, the noisy rays at an end of the arc)
    is left out. Falls back to least squares where fewer than ``ROBUST_KEEP_MIN`` of
    the directions keep a weight or the weighted design is ill-conditioned.
    Returns (a, b, c) and each direction's weight (all 1 for least squares)."""
    y = best * best
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    ls = (np.asarray(coef, dtype=np.float64), np.ones(best.size, dtype=np.float64))
    w = ls[1]
    for _ in range(iterations):
        model = np.sqrt(np.maximum(design @ coef, 1e-6))
        res = best - model
        scale = max(1.4826 * float(np.median(np.abs(res))), ROBUST_SCALE_MIN)
        w = tukey_weights(res, TUKEY_C * scale)
        keep = w > 0
        if keep.mean() < ROBUST_KEEP_MIN or np.linalg.cond(design[keep]) > MAX_CONDITION:
            return ls
        sw = np.sqrt(w)
        new, *_ = np.linalg.lstsq(design * sw[:, None], y * sw, rcond=None)
        done = bool(np.allclose(new, coef, atol=1e-4))
        coef = new
        if done:
            break
    return np.asarray(coef, dtype=np.float64), np.asarray(w, dtype=np.float64)


def _vertex(cost: FloatArray, k: NDArray[np.intp], sigmas: FloatArray) -> FloatArray:
    """Per row of ``cost`` (M, S), the blur at the vertex of the parabola in log sigma
    through its minimum ``k`` and the two neighbours (the end trials' and rows with a
    neighbour not finite keep their trial blur); within the neighbours."""
    x = np.log(sigmas)
    rows = np.arange(cost.shape[0])
    km = np.clip(k, 1, sigmas.size - 2)
    c0, c1, c2 = cost[rows, km - 1], cost[rows, km], cost[rows, km + 1]
    x0, x1, x2 = x[km - 1], x[km], x[km + 1]
    inner = (k == km) & np.isfinite(c0) & np.isfinite(c2)
    c0, c2 = np.where(inner, c0, c1), np.where(inner, c2, c1)
    # vertex of the parabola through (x0, c0), (x1, c1), (x2, c2): the slopes of the
    # two chords at their midpoints, the derivative linear between them
    with np.errstate(invalid="ignore", divide="ignore"):  # rows not inner: inf - inf
        s0, s2 = (c1 - c0) / (x1 - x0), (c2 - c1) / (x2 - x1)
        curv = (s2 - s0) / (0.5 * (x2 - x0))
        xv = 0.5 * (x0 + x1) - s0 / np.where(curv > 0, curv, np.inf)
    xv = np.where(inner & (curv > 0) & np.isfinite(xv), np.clip(xv, x0, x2), x[k])
    return np.asarray(np.exp(xv), dtype=np.float64)
