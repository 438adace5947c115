"""The step + ramp limb model (px, DN above the sky): each ray's profile as a blurred
step plus an inner ramp over a constant, its edge searched at trial blurs
(:func:`step_ramp_edges`), with the blur by direction where it is resolved
(:mod:`skyhold.vision_pi.edge_blur`). The search runs compiled (numba,
:mod:`skyhold.vision_pi.step_ramp_kernel`) or in numpy, switched by :func:`use_search`
(module state read at each call: ``_SEARCH``, ``_WINDOW_DTYPE``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.blur_median import median_blur
from skyhold.vision_pi.edge_blur import ANISOTROPY_MIN, DirectionalBlur, fit_directional_blur
from skyhold.vision_pi.edge_points import Edges, ray_profiles
from skyhold.vision_pi.smear_psf import PIXEL_VARIANCE

FloatArray = NDArray[np.float64]


COMPILED_SEARCH: Any
try:  # numba is a dependency, but has no wheels for 32-bit ARM (a Pi OS armv7l)
    from skyhold.vision_pi.step_ramp_kernel import step_ramp_search as COMPILED_SEARCH
except ImportError:  # pragma: no cover - exercised where numba is missing
    COMPILED_SEARCH = None


_SQRT_2PI = math.sqrt(2.0 * math.pi)


def step_ramp_edges(
    image: NDArray[np.float32],
    rays: FloatArray,
    centre: tuple[float, float],
    sigmas: tuple[float, ...],
    reach: float = 6.0,
    step: float = 0.5,
    inside_sigmas: float = 2.0,
    outside_sigmas: float = 3.0,
    search_px: float = 1.5,
    search_rays: int = 24,
    search_on: FloatArray | None = None,
    full_model: bool = True,
    directional: DirectionalBlur | None = None,
    median_choice: bool = False,
    directional_fit: bool = True,
    pixel_floor: bool = False,
) -> tuple[Edges, float, DirectionalBlur | None]:
    """Sub-pixel limb points by a local model of each ray's profile: the surface
    brightness just inside the limb as a level plus a linear ramp, cut at the limb
    ``e`` and blurred by a Gaussian of ``sigma`` px, over a constant (the sky's
    residual): p(x) = a Phi(z) + b sigma (z Phi(z) + phi(z)) + c, z = (e - x) / sigma
    (x along the outward ray, px). Fitted on the samples from ``inside_sigmas`` sigma
    (+1 px) inside to ``outside_sigmas`` sigma (+1 px) outside the steepest fall; (a, b, c) are
    linear, ``e`` is searched within max(``search_px``,
    ``sigma``) of the steepest fall: 7 positions, then 5 around the best at half
    the spacing, refined by a parabola through the residuals.

    Why: limb darkening (a Minnaert disc falls as mu^(2k - 1) towards its limb) and
    maria or cloud just inside the limb make the profile's fall asymmetric; the first
    moment of the fall (:func:`~skyhold.vision_pi.edge_points.subpixel_edges`) then moves inward by
    an amount that changes round the limb (-0.8 to +0.3 px at r = 20 px) and the centre with it. The
    ramp takes up the inner slope, so only the step at the limb places ``e``.
    The blur is measured by the same model: of ``sigmas`` (px,
    :func:`step_ramp_blurs`), the one whose fits leave the least residual on the same
    samples (the windows are those of the widest), on every k-th ray for about
    ``search_rays`` of them when there are more than twice that, or of ``search_on``
    (points near the limb, e.g. the first-moment limb points: a terminator's gradual
    fall, which no blur fits, would otherwise vote). ``full_model`` False fits the
    blurred step alone (a = the only parameter): less noise, for a faint limb.
    The same search also fits the blur as a function of direction
    (:mod:`skyhold.vision_pi.edge_blur`: a smear or an astigmatic PSF blurs the limb
    more in one direction); where that is resolvable, each ray is fitted with its own
    direction's blur, and ``directional`` (e.g. the last frame's) skips the search.
    ``median_choice``: the round blur is the one most rays fit best
    (:func:`skyhold.vision_pi.blur_median.median_blur`: with the least summed
    residual, a few rays with a mare in the blur zone choose it).
    ``directional_fit`` False: a round blur only (no directional fit on the search).
    ``pixel_floor``: a directional model whose narrowest edge is sharper than the
    pixel's own box (sigma^2 < ``PIXEL_VARIANCE`` in some direction) is not a PSF (the
    maria's pattern in the best blurs: wider where a mare's rim lies in the window) and
    is not used: the round blur instead.
    Returns (edges, sigma px, the directional model or None): the points, the sigma
    for each, and the step height ``a`` (DN) as ``inner``; rays whose step is not
    positive or whose best ``e`` is at the search's end are dropped; sigma is the
    model's rms blur where the model is used."""
    args = (reach, step, inside_sigmas, outside_sigmas, search_px, full_model)
    pool = rays if search_on is None else search_on
    lo, hi = min(sigmas), max(sigmas)
    if (
        directional is None
        and len(sigmas) > 1
        and (search_on is not None or rays.shape[0] > 2 * search_rays)
    ):
        sub = pool[:: max(1, pool.shape[0] // search_rays)]
        found = _step_ramp_search(image, sub, centre, sigmas, *args)
        model = (
            fit_directional_blur(found.phi, found.sse, found.ok, found.sigmas)
            if directional_fit
            else None
        )
        if (
            model is not None
            and model.anisotropy >= ANISOTROPY_MIN
            and not (pixel_floor and model.min_sigma**2 < PIXEL_VARIANCE)
        ):
            directional = model
        else:
            k = median_blur(found.sse, found.ok) if median_choice else None
            sigmas = (float(found.sigmas[_best_blur(found)[0] if k is None else k]),)
    if directional is not None:  # its own range (a hint comes with one trial blur)
        lo = max(_BLUR_FLOOR_PX, min(lo, directional.min_sigma))
        hi = max(hi, directional.max_sigma)
        edges = _directional_edges(image, rays, centre, directional, lo, hi, args)
        return edges, directional.mean_sigma, directional
    edges, sigma, _ = _step_ramp_fit(image, rays, centre, sigmas, *args)
    return edges, sigma, None


#: ratio between the blurs a directional model's rays are snapped to
_DIRECTIONAL_GRID_RATIO = 1.1


def _directional_edges(
    image: NDArray[np.float32],
    rays: FloatArray,
    centre: tuple[float, float],
    model: DirectionalBlur,
    lo: float,
    hi: float,
    args: tuple[float, float, float, float, float, bool],
) -> Edges:
    """Each ray's step + ramp edge at its own direction's blur (snapped to a grid of
    ratio 1.1 within [lo, hi] px). The rays of each grid blur are searched at that
    blur alone, on the windows of a search over the whole grid (``window_sigma``: its
    widest), so each ray's edge is the one a search over all the grid's blurs finds in
    its column, without the other columns' cost (a ray's fit at one blur does not
    depend on the others')."""
    d = rays - np.array(centre)
    phi = np.arctan2(d[:, 1], d[:, 0])
    want = model.sigma(phi, lo, hi)
    steps = np.rint(np.log(want / lo) / math.log(_DIRECTIONAL_GRID_RATIO))
    grid, col = np.unique(lo * _DIRECTIONAL_GRID_RATIO**steps, return_inverse=True)
    # rays within 1 px of the centre are dropped, as the search drops them
    keep = np.hypot(d[:, 0], d[:, 1]) > 1.0
    rays, col = rays[keep], col[keep]
    n = rays.shape[0]
    pts = np.zeros((n, 2))
    height = np.zeros(n)
    ok = np.zeros(n, dtype=bool)
    for g in np.unique(col):
        idx = np.flatnonzero(col == g)
        found = _step_ramp_search(
            image, rays[idx], centre, (float(grid[g]),), *args, float(grid[-1])
        )
        pts[idx] = found.rays + found.unit * found.e[:, 0, None]
        height[idx] = found.height[:, 0]
        ok[idx] = found.ok[:, 0]
    return Edges(
        np.asarray(pts[ok], dtype=np.float64),
        np.asarray(grid[col][ok], dtype=np.float64),
        np.asarray(height[ok], dtype=np.float64),
    )


def _cramer_sym3(
    m: tuple[FloatArray, ...], b: tuple[FloatArray, FloatArray, FloatArray]
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """x with M x = b for many symmetric 3 x 3 M at once (elementwise arrays
    m = (m00, m01, m02, m11, m12, m22)), by cofactors; singular -> 0."""
    m00, m01, m02, m11, m12, m22 = m
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    c11 = m00 * m22 - m02 * m02
    c12 = m01 * m02 - m00 * m12
    c22 = m00 * m11 - m01 * m01
    det = m00 * c00 + m01 * c01 + m02 * c02
    inv = np.where(np.abs(det) > 1e-12, 1.0 / np.where(det == 0, 1.0, det), 0.0)
    b0, b1, b2 = b
    x0 = (c00 * b0 + c01 * b1 + c02 * b2) * inv
    x1 = (c01 * b0 + c11 * b1 + c12 * b2) * inv
    x2 = (c02 * b0 + c12 * b1 + c22 * b2) * inv
    return x0, x1, x2


_Z_STEP = 1.0 / 64.0
_Z_MAX = 12.0
_Z_GRID = np.arange(-_Z_MAX, _Z_MAX + _Z_STEP / 2, _Z_STEP)
#: the blurred unit step Phi(z) and the blurred unit ramp z Phi(z) + phi(z) on _Z_GRID
_PHI = 0.5 * (1.0 + np.array([math.erf(z / math.sqrt(2.0)) for z in _Z_GRID]))
_STEP_TABLE = _PHI.astype(np.float32)
_RAMP_TABLE = (_Z_GRID * _PHI + np.exp(-0.5 * _Z_GRID**2) / _SQRT_2PI).astype(np.float32)


def _step_ramp_sse(
    xw: NDArray[np.float32],
    yw: NDArray[np.float32],
    ww: NDArray[np.float32],
    cand: FloatArray,
    sigma: FloatArray,
    full_model: bool = True,
) -> tuple[FloatArray, FloatArray]:
    """Residual sum of squares and step height of the step + ramp model with its edge
    at each of ``cand`` (N, K) px and blur ``sigma`` (K,) px, on each ray's window
    samples (positions ``xw``, values ``yw``, weights 0/1 ``ww``: (N, W)). Phi and
    the ramp by linear interpolation in 1/64-sigma tables (float32: the sums need
    ~1e-4 relative)."""
    sg = np.asarray(sigma, dtype=np.float32)[None, :, None]
    f = (cand.astype(np.float32)[:, :, None] - xw[:, None, :]) / (sg * np.float32(_Z_STEP))
    f += np.float32(_Z_MAX / _Z_STEP)
    np.clip(f, 0.0, _Z_GRID.size - 1.001, out=f)
    i = f.astype(np.int32)
    f -= i
    s0 = _STEP_TABLE[i]
    st = s0 + f * (_STEP_TABLE[i + 1] - s0)
    r0 = _RAMP_TABLE[i]
    rp = (r0 + f * (_RAMP_TABLE[i + 1] - r0)) * sg
    w = ww[:, None, :]
    y = (yw * ww)[:, None, :]
    sw = st * w
    rw = rp * w
    shape = cand.shape
    m = (
        (sw * st).sum(-1, dtype=np.float64),
        sw.sum(-1, dtype=np.float64),
        (sw * rp).sum(-1, dtype=np.float64),
        np.broadcast_to(ww.sum(-1, dtype=np.float64)[:, None], shape),
        rw.sum(-1, dtype=np.float64),
        (rw * rp).sum(-1, dtype=np.float64),
    )
    b = (
        (st * y).sum(-1, dtype=np.float64),
        np.broadcast_to(y.sum(-1, dtype=np.float64), shape),
        (rp * y).sum(-1, dtype=np.float64),
    )
    yy = (y * y).sum(-1, dtype=np.float64)
    if not full_model:  # the blurred step alone
        a0 = np.where(m[0] > 1e-12, b[0] / np.where(m[0] > 1e-12, m[0], 1.0), 0.0)
        return np.asarray(yy - a0 * b[0]), np.asarray(a0)
    x = _cramer_sym3(m, b)
    sse = yy - (x[0] * b[0] + x[1] * b[1] + x[2] * b[2])
    return np.asarray(sse), np.asarray(x[0])


def _step_ramp_search_numpy(
    xw: NDArray[np.float32],
    yw: NDArray[np.float32],
    ww: NDArray[np.float32],
    e0: FloatArray,
    sg: FloatArray,
    search_px: float,
    full_model: bool = True,
) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """The step + ramp edge search (numpy; :mod:`skyhold.vision_pi.step_ramp_kernel` is
    the compiled one): per ray (windows ``xw, yw, ww`` (N, W), steepest fall ``e0``)
    and blur of ``sg`` (S,): 7 candidates within max(``search_px``, sigma) of ``e0``,
    5 around the best at half the spacing, a parabola through the residuals.
    Returns edge px, residual sum of squares, step height and validity, each (N, S)."""
    nr, ns = xw.shape[0], sg.size
    n2, s2 = np.arange(nr)[:, None], np.arange(ns)[None, :]
    centre_e = np.repeat(e0[:, None], ns, axis=1)  # (N, S)
    half = np.maximum(search_px, sg)  # (S,)
    ok = np.ones((nr, ns), dtype=bool)
    e = best_sse = best_h = centre_e
    for stage, nk in enumerate((7, 5)):
        base = np.linspace(-1.0, 1.0, nk)
        cand = centre_e[:, :, None] + half[None, :, None] * base[None, None, :]  # (N,S,K)
        sse, height = _step_ramp_sse(
            xw, yw, ww, cand.reshape(nr, ns * nk), np.repeat(sg, nk), full_model
        )
        sse, height = sse.reshape(nr, ns, nk), height.reshape(nr, ns, nk)
        j = np.argmin(sse, axis=2)
        if stage == 0:
            ok &= (j > 0) & (j < nk - 1)  # the edge is not within the search
        jc = np.clip(j, 1, nk - 2)
        spacing = 2.0 * half / (nk - 1)
        if stage == 1:
            lo, mid, hi = sse[n2, s2, jc - 1], sse[n2, s2, jc], sse[n2, s2, jc + 1]
            den = lo - 2.0 * mid + hi
            frac = np.where(den > 0, 0.5 * (lo - hi) / np.where(den > 0, den, 1.0), 0.0)
            e = cand[n2, s2, jc] + np.clip(frac, -1.0, 1.0) * spacing[None, :]
            best_sse, best_h = mid, height[n2, s2, jc]
        centre_e = cand[n2, s2, jc]
        half = spacing  # the next stage spans +-1 spacing around the best
    ok &= best_h > 0
    return e, best_sse, best_h, ok


_SEARCH: Any = COMPILED_SEARCH if COMPILED_SEARCH is not None else _step_ramp_search_numpy


def warm_up() -> None:
    """Load (on a fresh install: compile, ~1.7 s) the compiled step + ramp kernel now
    rather than on the first frame; a no-op without numba. Compiles the kernel itself,
    whichever search :func:`use_search` chose."""
    if COMPILED_SEARCH is not None:
        one = np.zeros((1, 4))
        COMPILED_SEARCH(one, one, one, np.zeros(1), np.ones(1), 1.5, True)


_WINDOW_DTYPE: Any = np.float64 if COMPILED_SEARCH is not None else np.float32


def use_search(compiled: bool) -> None:
    """The step + ramp search by the compiled kernel (when numba has it) or by numpy
    (same edges within 1e-3 px). A service runs numpy while the kernel compiles on
    another thread (a call to a kernel being compiled waits for the whole compile:
    seconds on a fresh install), and switches between frames on its own thread."""
    global _SEARCH, _WINDOW_DTYPE
    if compiled and COMPILED_SEARCH is not None:
        _SEARCH, _WINDOW_DTYPE = COMPILED_SEARCH, np.float64
    else:
        _SEARCH, _WINDOW_DTYPE = _step_ramp_search_numpy, np.float32


def _step_ramp_fit(
    image: NDArray[np.float32],
    rays: FloatArray,
    centre: tuple[float, float],
    sigmas: tuple[float, ...],
    reach: float = 6.0,
    step: float = 0.5,
    inside_sigmas: float = 2.0,
    outside_sigmas: float = 3.0,
    search_px: float = 1.5,
    full_model: bool = True,
) -> tuple[Edges, float, list[float]]:
    """:func:`step_ramp_edges` for each blur of ``sigmas`` at once (windows set by
    the widest): the edges at the blur whose fits leave the least mean squared
    residual on those same samples, that blur (px) and each blur's cost (DN^2 per
    sample, over the rays every blur fits)."""
    found = _step_ramp_search(
        image, rays, centre, sigmas, reach, step, inside_sigmas, outside_sigmas, search_px,
        full_model,
    )  # fmt: skip
    empty = np.empty(0)
    if found.rays.shape[0] == 0 or found.sigmas.size == 0:
        return Edges(np.empty((0, 2)), empty, empty), float(found.sigmas.max(initial=1.0)), []
    k, costs = _best_blur(found)
    sel = found.ok[:, k]
    pts = found.rays[sel] + found.unit[sel] * found.e[sel, k, None]
    sigma = float(found.sigmas[k])
    edges = Edges(
        np.asarray(pts, dtype=np.float64), np.full(int(sel.sum()), sigma), found.height[sel, k]
    )
    return edges, sigma, costs


@dataclass(frozen=True)
class _RaySearch:
    """The step + ramp search on rays for several blurs: the rays kept (N, 2) px (not
    within 1 px of the centre), their outward unit vectors (N, 2) and directions phi
    (N,) rad, and per ray and blur of ``sigmas`` (S,) px the edge along the ray
    ``e``, residual sum of squares ``sse``, step height ``height`` (N, S) and
    validity ``ok``; ``samples``: mean samples in a window."""

    rays: FloatArray
    unit: FloatArray
    phi: FloatArray
    sigmas: FloatArray
    e: FloatArray
    sse: FloatArray
    height: FloatArray
    ok: NDArray[np.bool_]
    samples: float


def _best_blur(found: _RaySearch) -> tuple[int, list[float]]:
    """The blur (index) whose fits leave the least mean squared residual on the rays
    every blur fits, and each blur's cost (DN^2 per sample)."""
    ok, best_sse, samples, sg = found.ok, found.sse, found.samples, found.sigmas
    common = ok.all(axis=1)
    if common.any():
        costs = [float(c) / samples for c in best_sse[common].mean(axis=0)]
    else:
        costs = [
            float(np.mean(best_sse[ok[:, k], k])) / samples if ok[:, k].any() else math.inf
            for k in range(sg.size)
        ]
    return int(np.argmin(costs)), costs


def _step_ramp_search(
    image: NDArray[np.float32],
    rays: FloatArray,
    centre: tuple[float, float],
    sigmas: tuple[float, ...],
    reach: float = 6.0,
    step: float = 0.5,
    inside_sigmas: float = 2.0,
    outside_sigmas: float = 3.0,
    search_px: float = 1.5,
    full_model: bool = True,
    window_sigma: float | None = None,
    fall_mid: bool = False,
) -> _RaySearch:
    """Sample each ray's profile (one cv2.remap), take one window per ray around its
    steepest fall (set by the widest blur, so all blurs are compared on the same
    samples; ``window_sigma`` px, if wider, sets them instead) and run the step + ramp
    search for every blur. ``fall_mid``: around the middle of the fall's half-maximum
    run instead (:func:`_fall_mid`: a smear's edge is a ramp whose fall is flat, the
    steepest sample anywhere on it)."""
    cu, cv = centre
    d = rays - np.array([cu, cv])
    dist = np.hypot(d[:, 0], d[:, 1])
    keep = dist > 1.0
    rays, d, dist = rays[keep], d[keep], dist[keep]
    sg = np.asarray(sigmas, dtype=np.float64)
    if rays.shape[0] == 0 or sg.size == 0:
        none = np.empty((0, sg.size))
        return _RaySearch(
            np.empty((0, 2)), np.empty((0, 2)), np.empty(0), sg, none, none, none,
            np.empty((0, sg.size), dtype=bool), 1.0,
        )  # fmt: skip
    unit = d / dist[:, None]
    offsets = np.arange(-reach, reach + step / 2, step)
    prof = ray_profiles(image, rays, unit, offsets)
    fall = prof[:, :-1] - prof[:, 1:]
    if fall_mid:
        mid = _fall_mid(np.asarray(fall, dtype=np.float64))
        k0 = np.rint(mid).astype(np.intp)
        e0 = offsets[0] + (mid + 0.5) * step
    else:
        k0 = np.argmax(fall, axis=1)
        e0 = offsets[k0] + 0.5 * step
    # one window per ray (around the steepest fall), so the candidates' residuals
    # are sums over the same samples
    ws = max(float(sg.max()), window_sigma or 0.0)
    n_in = math.ceil((inside_sigmas * ws + 1.0) / step)
    n_out = math.ceil((outside_sigmas * ws + 1.0) / step) + 1
    idx = k0[:, None] + np.arange(-n_in + 1, n_out + 1)[None, :]
    m = offsets.size
    ww = ((idx >= 0) & (idx < m)).astype(_WINDOW_DTYPE)
    idx = np.clip(idx, 0, m - 1)
    rows = np.arange(rays.shape[0])[:, None]
    xw = offsets[idx].astype(_WINDOW_DTYPE)
    yw = np.asarray(prof[rows, idx], dtype=_WINDOW_DTYPE)
    e, best_sse, best_h, ok = _SEARCH(xw, yw, ww, e0, sg, search_px, full_model)
    samples = max(1.0, float(ww.sum(-1).mean()))
    phi = np.arctan2(unit[:, 1], unit[:, 0])
    return _RaySearch(rays, unit, phi, sg, e, best_sse, best_h, ok, samples)


def _fall_mid(fall: FloatArray) -> FloatArray:
    """Per row of ``fall`` (N, M) (a profile's fall between samples), the middle
    (fractional index) of the run of samples around its maximum that fall by at least
    half that maximum. A Gaussian edge's fall peaks at the edge, and this is its
    peak. A straight smear's edge is a ramp of the smear's length whose fall is flat
    (the box's, rounded by the optics' sigma): its largest sample lies anywhere on it,
    at a corner when the optics are sharp (a 6.4 px ramp under s0 0.3 px), and the
    step + ramp search, which looks for the edge within max(1.5 px, sigma) of it, then
    does not reach the ramp's middle (half the box, sqrt(3) sigma away) at the blurs
    near the smear's own. The middle of the half-maximum run is the ramp's middle for
    any optics sigma. The run is that of the fall smoothed over one pixel (a 1-2-1 tent
    on the half-pixel samples): under sharp optics the image's pixels carry the ramp in
    pixel-sized lumps (a segment over a 0.3 px Gaussian on the pixel grid is a
    rasterised line), which broke the run of the raw fall short on some rays and made
    the models' measure jump below s0 ~0.33 px (1.15 -> 1.62 px^2 from s0 0.30 to
    0.34 on a 5.5 px smear; smoothed 1.73 -> 1.70)."""
    n, m = fall.shape
    rows = np.arange(n)
    if m >= 3:
        sm = fall.copy()
        sm[:, 1:-1] = 0.25 * fall[:, :-2] + 0.5 * fall[:, 1:-1] + 0.25 * fall[:, 2:]
        fall = sm
    k0 = np.argmax(fall, axis=1)
    half = 0.5 * fall[rows, k0]
    below = fall < half[:, None]
    j = np.arange(m)[None, :]
    left = np.where(below & (j < k0[:, None]), j, -1).max(axis=1) + 1
    right = np.where(below & (j > k0[:, None]), j, m).min(axis=1) - 1
    return np.asarray(0.5 * (left + right), dtype=np.float64)


_BLUR_FLOOR_PX = 0.3


def step_ramp_blurs(measured: float, floor: float = _BLUR_FLOOR_PX) -> tuple[float, ...]:
    """The blurs (px) that :func:`step_ramp_edges` tries for a limb whose first-moment
    edges measured ``measured`` px: max(floor, measured x 0.3 .. 1.6). That measure
    is not the PSF: limb darkening inside the limb widens it (1.0 px for a 0.23 px
    blur on a Minnaert disc at r = 20 px), the window truncates it (1.84 px for 2.84)."""
    return tuple(sorted({max(floor, f * measured) for f in (0.3, 0.45, 0.6, 0.8, 1.0, 1.25, 1.6)}))


def psf_sigma(edge_sigma: float) -> float:
    """The PSF's Gaussian sigma (px) from a limb edge's fitted width ``edge_sigma`` px:
    less the pixel's own box (variance 1/12 px^2), at least 0.3 px."""
    return math.sqrt(max(0.09, edge_sigma * edge_sigma - 1.0 / 12.0))
