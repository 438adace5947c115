"""Cramer-Rao lower bound (CRLB) on the Moon's centre in the robustness suites' frames.

What any unbiased estimator can reach on a frame of tests/vision_pi/render.py or
render_optics.py, from the renderer's own noise model: a pixel of mean mu (DN, exposed)
is Gaussian with variance mu / electrons_per_dn + read_noise^2, then rounded to an
integer DN and clipped to 0..full_scale. The Fisher information of one such pixel about
its mean, J(mu), is computed exactly (:func:`pixel_information`: a sum over the 256
output levels), so quantisation (~1/12 DN^2 where sigma >> 1 DN) and clipping (a
saturated pixel, mu >> full_scale, carries ~no information; a sky pixel clipped at 0
carries less) come out of the one formula. Every parameter reaches the pixels only
through their means, so the frame's Fisher matrix is

    F_ij = sum over pixels of J(mu) (d mu / d theta_i) (d mu / d theta_j),

the derivatives by central differences of the renderer's noise-free expected frame.
theta holds the centre (u, v, px) and the nuisances an estimator does not know: radius
(px), blur (px), the Moon's brightness (``moon_dn``, DN), the Sun's direction (two
tangent angles, rad: ``sun_phase`` along the phase, ``sun_limb`` across it, regular at
full Moon where the limb angle is not), the law's parameter (``law_k``) and the sky
level (DN); for the optics frames the PSF's size (and a motion smear's direction)
instead of blur and law. Maria, craters, cloud, lights, the sky's gradient and
vignetting are taken as known and JPEG as absent: knowing a parameter or reading the
frame before its compression can only add information, so the centre bound (the
(u, v) block of F^-1) stays a LOWER bound for these frames. With ``maria_free`` (CLI
``--maria-free``) every mare's centre (two tangent angles, rad), angular radius (rad)
and albedo are nuisances too: the bound of an estimator that does not know the albedo
map (its rim width, a constant of the family, and the optics frames' craters stay
known). A mare no pixel sees (far side, night side) has zero rows, dropped by
:func:`centre_covariance`; the table prints the scaled Fisher matrix's condition
number: up to ~7e7 on the suites' frames, its weakest direction a mare's own radius
against its centre (a mare of which one edge is seen: a sliver at the limb), with
~3e-5 of it on the Moon's centre; a pseudo-inverse dropping eigenvalues below 1e-9,
1e-7 or 1e-6 of the largest gives the same centre bound to 4 digits there (robust blur
half 640x480), so the plain inverse is kept.

Sampling: the renderers average SUPERSAMPLE^2 = 16 points a pixel, so their expected
frame moves in jumps as the limb crosses those points, and differences of it are the
sampler's jumps, not the scene's derivative (a half Moon's bound then moved by 30 % with
the step). The bound is the continuous scene's: the expected frames are rendered here at
``FINE`` = 16 points a pixel side (8 where the Moon's box is large: a 2592x1944 frame;
the bound moves by <= ~8 % from 8 to 32, by ~2 % from 16 to 32 on 640x480 half Moons),
the steps a few of those points: u, v and radius by 1/8 px (the central difference's
own error ~ (h / blur)^2 / 6 < 2 % at blur >= 0.4 px), angles and the law's parameter
by 2e-3, blur and PSF size by 0.02 px. :func:`render_bound` and :func:`optics_bound`
take a ``step_scale``; the table prints the bound at half the steps over the bound (h/2:
~1.00 where the steps do not matter).

``python -m tests.vision_pi.crlb [--maria-free] [--modes MODE,...] [SUITE...]`` prints,
for every NOT_MET case of the three robustness suites (and a few in-bound cases), the
bound, the worst error measured, the CRLB and the chance that an efficient unbiased
estimator misses the bound on at least one of the case's frames; ``--maria-free`` the
cases with maria only, their bound with the maria known and unknown; ``--modes`` only
the cases of those camera modes.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from functools import lru_cache
from types import ModuleType
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtr

from . import render as render_mod
from . import render_optics as optics_mod
from .render import Mare, Scene, moon_signal, sky_signal
from .render_optics import Cap, OpticsScene, Psf, optics_signal

F64 = NDArray[np.float64]
Case = tuple[str, str, str]  # kind, phase, camera mode
MareLike = Mare | Cap

#: the finite-difference step of a parameter at step_scale 1 (px, rad or the law's unit)
SUB_STEP = 0.125
#: sub-samples a pixel side for the bound's expected frames, and the cap on their number
FINE = 16
FINE_POINTS = 4_000_000
ANGLE_STEP = 2e-3
WIDTH_STEP = 0.02
#: the chance (per run of a case) above which a case counts as noise-limited
NOISE_LIMITED_P = 0.05
#: the disc's own parameters and their steps at step_scale 1, in both renderers' bounds
_DISC_STEPS: tuple[tuple[str, float], ...] = (
    ("u", SUB_STEP),
    ("v", SUB_STEP),
    ("radius", SUB_STEP),
    ("moon_dn", 1.0),
    ("sun_phase", ANGLE_STEP),
    ("sun_limb", ANGLE_STEP),
)


# ----------------------------------------------------------------------------- core


@lru_cache(maxsize=8)
def _information_table(
    electrons_per_dn: float, read_noise_dn: float, full_scale: int
) -> tuple[F64, F64]:
    """J(mu) (1/DN^2) on a grid of mu (DN), 0 to full_scale + 60 by 0.05 DN (J varies
    on the scale of sigma >= read_noise_dn)."""
    mu = np.arange(0.0, full_scale + 60.0, 0.05)
    var = np.maximum(mu, 0.0) / electrons_per_dn + read_noise_dn**2
    sig = np.sqrt(var)
    dsig = np.where(mu > 0.0, 0.5 / (sig * electrons_per_dn), 0.0)  # d sigma / d mu
    edges = np.arange(full_scale, dtype=np.float64) + 0.5  # between levels k and k + 1
    t = (edges[None, :] - mu[:, None]) / sig[:, None]
    dt = -1.0 / sig[:, None] - t * (dsig / sig)[:, None]  # d t / d mu
    # P(level <= k) and its derivative, with the clipped ends: level 0 takes all below
    # 0.5, level full_scale all above full_scale - 0.5
    cdf = np.concatenate([np.zeros((mu.size, 1)), ndtr(t), np.ones((mu.size, 1))], axis=1)
    upper = np.concatenate([np.ones((mu.size, 1)), ndtr(-t), np.zeros((mu.size, 1))], axis=1)
    dens = np.exp(-0.5 * t * t) / math.sqrt(2.0 * math.pi) * dt
    dcdf = np.concatenate([np.zeros((mu.size, 1)), dens, np.zeros((mu.size, 1))], axis=1)
    # p_k = cdf[k + 1] - cdf[k]; above the mean from the upper tails (keeps the digits)
    above = cdf[:, :-1] > 0.5
    p = np.where(above, upper[:, :-1] - upper[:, 1:], cdf[:, 1:] - cdf[:, :-1])
    dp = dcdf[:, 1:] - dcdf[:, :-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 1e-300, dp * dp / p, 0.0)
    return mu, np.asarray(terms.sum(axis=1))


def pixel_information(
    mu: F64, electrons_per_dn: float, read_noise_dn: float, full_scale: int = 255
) -> F64:
    """The Fisher information (1/DN^2) of one pixel's integer, clipped reading about its
    mean ``mu`` (DN); about 1 / (var + 1/12) where the pixel is far from both clips, ->
    0 above full scale."""
    grid, table = _information_table(electrons_per_dn, read_noise_dn, full_scale)
    return np.asarray(np.interp(mu, grid, table, left=table[0], right=0.0))


@dataclass(frozen=True)
class Step:
    """A parameter's finite difference: step ``h`` (its unit) and the scheme: central,
    or one-sided (second order) where the parameter cannot go below ``h`` (a blur near
    0) or the renderer's kernel changes size across the step."""

    name: str
    h: float
    scheme: str = "central"  # "central", "forward" or "backward"


def gradients(mean: Callable[[Mapping[str, float]], F64], steps: Sequence[Step]) -> F64:
    """d mean / d theta for each step (rows), ``mean(delta)`` the expected frame (DN)
    with the parameters moved by ``delta`` from the scene's."""
    out = []
    for s in steps:
        if s.scheme == "central":
            g = (mean({s.name: s.h}) - mean({s.name: -s.h})) / (2.0 * s.h)
        else:
            h = s.h if s.scheme == "forward" else -s.h
            g = (-3.0 * mean({}) + 4.0 * mean({s.name: h}) - mean({s.name: 2.0 * h})) / (2.0 * h)
        out.append(g.ravel())
    return np.asarray(out)


def fisher(grads: F64, info: F64) -> F64:
    """F = sum over pixels of info x grad grad^T; ``grads`` (params, pixels)."""
    return np.asarray((grads * info.ravel()[None, :]) @ grads.T)


def centre_covariance(fim: F64) -> F64:
    """The (u, v) block (px^2) of F^-1, parameters 0 and 1 the centre. A nuisance with no
    information (its row 0: e.g. the law's parameter on an unlit frame) is dropped."""
    d = np.sqrt(np.maximum(np.diag(fim), 0.0))
    keep = d > 1e-12 * d.max()
    if not (keep[0] and keep[1]):
        return np.full((2, 2), math.inf)
    f = fim[np.ix_(keep, keep)] / np.outer(d[keep], d[keep])  # unit diagonal: conditioning
    cov = np.linalg.inv(f)[:2, :2] / np.outer(d[:2], d[:2])
    return np.asarray(0.5 * (cov + cov.T))


def worst_axis_std(cov: F64) -> float:
    """The std (px) along the covariance's worst axis."""
    return math.sqrt(float(np.linalg.eigvalsh(cov)[-1]))


def radial_rms(cov: F64) -> float:
    """sqrt(E|e|^2) = sqrt(trace) (px)."""
    return math.sqrt(float(np.trace(cov)))


_GL_X, _GL_W = np.polynomial.legendre.leggauss(200)


def miss_probability(cov: F64, bound: float) -> float:
    """P(|e| > bound) for a 2-D Gaussian error e ~ N(0, cov) (px^2, px).

    With eigenvalues l1 >= l2 and e = (sqrt(l1) z1, sqrt(l2) z2): outside if
    |z1| > a = bound / sqrt(l1), else if |z2| > sqrt(bound^2 - l1 z1^2) / sqrt(l2);
    z1 = a sin(t) makes the integrand smooth on t in [0, pi/2] (Gauss-Legendre)."""
    l2, l1 = (max(float(x), 0.0) for x in np.linalg.eigvalsh(cov))
    if l1 == 0.0:
        return 0.0 if bound > 0 else 1.0
    a = bound / math.sqrt(l1)
    tail = math.erfc(a / math.sqrt(2.0))  # |z1| > a
    if l2 == 0.0:
        return tail
    t = (_GL_X + 1.0) * (math.pi / 4.0)  # nodes on [0, pi/2]
    w = _GL_W * (math.pi / 4.0)
    z1 = a * np.sin(t)
    dens = np.exp(-0.5 * z1 * z1) / math.sqrt(2.0 * math.pi)
    q2 = _erfc(bound * np.cos(t) / math.sqrt(2.0 * l2))  # P(|z2| > sqrt(b^2 - l1 z1^2) / sqrt(l2))
    inner = 2.0 * float(np.sum(w * dens * q2 * a * np.cos(t)))  # both signs of z1
    return min(1.0, tail + inner)


def _erfc(x: F64) -> F64:
    return np.asarray(2.0 * ndtr(-x * math.sqrt(2.0)))


def any_miss_probability(covs: Sequence[F64], bound: float) -> float:
    """P(at least one frame out of bound), the frames' errors independent."""
    p_in = 1.0
    for c in covs:
        p_in *= 1.0 - miss_probability(c, bound)
    return 1.0 - p_in


# ------------------------------------------------------------- the renderers' frames


@dataclass(frozen=True)
class Box:
    """A window of the frame (px): columns x0..x0 + w - 1, rows y0..y0 + h - 1."""

    x0: int
    y0: int
    w: int
    h: int

    @staticmethod
    def around(x0: int, y0: int, w: int, h: int, pad: int, width: int, height: int) -> Box:
        xa, ya = max(0, x0 - pad), max(0, y0 - pad)
        xb, yb = min(width, x0 + w + pad), min(height, y0 + h + pad)
        return Box(xa, ya, xb - xa, yb - ya)

    def crop(self, img: F64) -> F64:
        return np.asarray(img[self.y0 : self.y0 + self.h, self.x0 : self.x0 + self.w])


def _sun_moved(phase: float, limb: float, d_phase: float, d_limb: float) -> tuple[float, float]:
    """(phase, limb angle) of the Sun's direction s moved by d_phase along e1 = ds/dphase
    and d_limb along e2 = (-sin t, cos t, 0) (both unit, normal to s): a chart of the
    sphere regular at every phase, full Moon included."""
    sa, ca, st, ct = math.sin(phase), math.cos(phase), math.sin(limb), math.cos(limb)
    s = np.array([sa * ct, sa * st, ca])
    e1 = np.array([ca * ct, ca * st, -sa])
    e2 = np.array([-st, ct, 0.0])
    m = s + d_phase * e1 + d_limb * e2
    m /= np.linalg.norm(m)
    return math.acos(max(-1.0, min(1.0, float(m[2])))), math.atan2(float(m[1]), float(m[0]))


#: the names of mare i's parameters: its centre's two tangent offsets (rad), radius
#: (rad) and albedo (relative to the highlands)
MARE_PARAMS = ("a", "b", "radius", "albedo")


def mare_names(i: int) -> tuple[str, ...]:
    """The parameter names of the scene's i-th mare (``mare{i}_a`` ...)."""
    return tuple(f"mare{i}_{p}" for p in MARE_PARAMS)


def _tangent_basis(c: F64) -> tuple[F64, F64]:
    """Two unit vectors normal to the unit vector ``c`` and to each other (built on the
    axis least aligned with c: regular at every c, the disc's centre included)."""
    axis = np.zeros(3)
    axis[int(np.argmin(np.abs(c)))] = 1.0
    e1 = np.cross(c, axis)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(c, e1)


def _mare_moved(m: MareLike, d_a: float, d_b: float, d_r: float, d_alb: float) -> MareLike:
    """The mare (render.py's Mare, or render_optics.py's Cap: albedo ``factor``) with
    its centre moved by d_a, d_b (rad, along :func:`_tangent_basis`, renormalised), its
    angular radius by d_r (rad) and its albedo by d_alb. A Mare's rim width stays: it is
    one constant of the renderer's maria family (Mare.rim = 0.04 rad for every mare
    drawn), and knowing a parameter only adds information, so the bound with it fixed is
    still a lower bound of the maria-unknown problem (a Cap has a hard edge, no rim)."""
    c = np.asarray(m.centre, dtype=np.float64)
    e1, e2 = _tangent_basis(c)
    n = c + d_a * e1 + d_b * e2
    n /= np.linalg.norm(n)
    centre = (float(n[0]), float(n[1]), float(n[2]))
    if isinstance(m, Cap):
        return replace(m, centre=centre, radius=m.radius + d_r, factor=m.factor + d_alb)
    return replace(m, centre=centre, radius=m.radius + d_r, albedo=m.albedo + d_alb)


def _maria_moved(maria: tuple[MareLike, ...], delta: Mapping[str, float]) -> tuple[MareLike, ...]:
    out = []
    for i, m in enumerate(maria):
        d = [delta.get(n, 0.0) for n in mare_names(i)]
        out.append(_mare_moved(m, *d) if any(d) else m)
    return tuple(out)


def _moved(scene: Any, delta: Mapping[str, float]) -> Any:
    """The scene with its parameters moved (sun_* by :func:`_sun_moved`, mare*_ by
    :func:`_mare_moved`, sky by the caller)."""
    kw = {
        k: getattr(scene, k) + d
        for k, d in delta.items()
        if not k.startswith(("sun", "sky", "mare"))
    }
    if any(k.startswith("mare") for k in delta):
        kw["maria"] = _maria_moved(scene.maria, delta)
    if "sun_phase" in delta or "sun_limb" in delta:
        kw["phase"], kw["limb_angle"] = _sun_moved(
            scene.phase, scene.limb_angle, delta.get("sun_phase", 0.0), delta.get("sun_limb", 0.0)
        )
    return replace(scene, **kw)


@contextmanager
def _supersampled(module: ModuleType, box_px: int) -> Iterator[None]:
    """The renderer's SUPERSAMPLE set to ``FINE`` (8 if that passes FINE_POINTS points)."""
    original = getattr(module, "SUPERSAMPLE")  # noqa: B009 (either renderer's module)
    setattr(module, "SUPERSAMPLE", FINE if box_px * FINE * FINE <= FINE_POINTS else FINE // 2)  # noqa: B010
    try:
        yield
    finally:
        setattr(module, "SUPERSAMPLE", original)  # noqa: B010


def _step_list(names_steps: Sequence[tuple[str, float]], scale: float) -> list[Step]:
    return [Step(n, h * scale) for n, h in names_steps]


@dataclass(frozen=True)
class Bound:
    """A frame's Fisher matrix over ``names`` (u, v first) and its centre bound."""

    fim: F64
    names: tuple[str, ...]

    @property
    def cov(self) -> F64:
        """The (u, v) covariance bound (px^2), every nuisance unknown."""
        return centre_covariance(self.fim)

    def known(self, *names: str) -> F64:
        """The (u, v) bound with the parameters ``names`` known (not estimated): e.g.
        the radius from the camera model, which a radius prior gives the detector."""
        keep = [i for i, n in enumerate(self.names) if n not in names]
        return centre_covariance(self.fim[np.ix_(keep, keep)])

    @property
    def std(self) -> float:
        return worst_axis_std(self.cov)

    @property
    def rms(self) -> float:
        return radial_rms(self.cov)


def _bound(
    mean: Callable[[Mapping[str, float]], F64],
    steps: Sequence[Step],
    info: F64,
    outside_sky: float,
) -> Bound:
    g = gradients(mean, steps)
    fim = fisher(g, info)
    names = tuple(s.name for s in steps)
    fim[names.index("sky"), names.index("sky")] += outside_sky
    return Bound(fim, names)


def render_bound(scene: Scene, step_scale: float = 1.0, maria_free: bool = False) -> Bound:
    """The centre bound of a tests/vision_pi/render.py frame (Minnaert or lunar-Lambert);
    ``maria_free``: every mare's centre, radius and albedo are nuisances too (the
    estimator does not know the albedo map)."""
    _, _, patch = moon_signal(scene)
    with _supersampled(render_mod, patch.size):
        return _render_bound(scene, step_scale, maria_free)


def _mare_steps(scene: Scene | OpticsScene, scale: float) -> list[Step]:
    """The maria's steps: centre offsets and radius by SUB_STEP / radius (rad: the mare's
    edge moves by 1/8 px at the disc's centre, as u, v do, a few of the FINE samples;
    less towards the limb, where the blur smooths it), albedo by 0.01 (the frame is
    linear in it where the mare is the darkest cap)."""
    ang = SUB_STEP / scene.radius
    out: list[Step] = []
    for i in range(len(scene.maria)):
        a, b, r, alb = mare_names(i)
        out += _step_list([(a, ang), (b, ang), (r, ang), (alb, 0.01)], scale)
    return out


def _render_bound(scene: Scene, step_scale: float, maria_free: bool = False) -> Bound:
    sky = sky_signal(scene).astype(np.float64)
    x0, y0, patch = moon_signal(scene)
    box = Box.around(x0, y0, patch.shape[1], patch.shape[0], 2, scene.width, scene.height)
    sky_box = box.crop(sky)

    def mean(delta: Mapping[str, float]) -> F64:
        mx, my, mp = moon_signal(_moved(scene, delta))
        canvas = np.zeros((box.h, box.w))
        xa, ya = max(mx, box.x0), max(my, box.y0)
        xb = min(mx + mp.shape[1], box.x0 + box.w)
        yb = min(my + mp.shape[0], box.y0 + box.h)
        if xb > xa and yb > ya:
            canvas[ya - box.y0 : yb - box.y0, xa - box.x0 : xb - box.x0] = mp[
                ya - my : yb - my, xa - mx : xb - mx
            ]
        return np.asarray(scene.exposure * (sky_box + canvas) + delta.get("sky", 0.0))

    full = scene.exposure * sky
    full[y0 : y0 + patch.shape[0], x0 : x0 + patch.shape[1]] += scene.exposure * patch
    j_full = pixel_information(full, scene.electrons_per_dn, scene.read_noise_dn, scene.full_scale)
    outside = float(j_full.sum() - box.crop(j_full).sum())  # d mu / d sky = 1 there
    steps = _step_list([*_DISC_STEPS, ("law_k", ANGLE_STEP), ("sky", 1.0)], step_scale)
    hb = WIDTH_STEP * step_scale
    steps.append(Step("blur", hb, "central" if scene.blur >= 1.5 * hb else "forward"))
    if maria_free:
        steps += _mare_steps(scene, step_scale)
    return _bound(mean, steps, box.crop(j_full), outside)


def optics_bound(scene: OpticsScene, step_scale: float = 1.0, maria_free: bool = False) -> Bound:
    """The centre bound of a tests/vision_pi/render_optics.py frame (JPEG not modelled:
    it only loses information); ``maria_free``: the 4 maria's centres, radii and albedo
    factors are nuisances too (the 60 craters stay known: a lower bound still)."""
    n = math.ceil(2.0 * scene.radius) + optics_mod.psf_kernel(scene).shape[0] + 8
    with _supersampled(optics_mod, n * n):
        return _optics_bound(scene, step_scale, maria_free)


def _optics_bound(scene: OpticsScene, step_scale: float, maria_free: bool = False) -> Bound:
    full = optics_signal(scene)
    kern = optics_mod.psf_kernel(scene).shape[0]
    margin = kern // 2 + 3
    x0 = math.floor(scene.u - scene.radius) - margin
    y0 = math.floor(scene.v - scene.radius) - margin
    n = math.ceil(2.0 * scene.radius) + 2 * margin + 2
    box = Box.around(x0, y0, n, n, 2, scene.width, scene.height)

    def mean(delta: Mapping[str, float]) -> F64:
        sc = _moved(scene, delta)
        if "sky" in delta:
            sc = replace(sc, sky_dn=sc.sky_dn + delta["sky"])
        return box.crop(optics_signal(sc))

    j_full = pixel_information(full, scene.electrons_per_dn, scene.read_noise_dn, 255)
    dsky = optics_signal(replace(scene, sky_dn=scene.sky_dn + 1.0)) - full  # vignetting
    outside = float((j_full * dsky * dsky).sum() - box.crop(j_full * dsky * dsky).sum())
    pairs = [*_DISC_STEPS, ("sky", 1.0)]
    if scene.psf == "motion":
        pairs.append(("psf_angle", ANGLE_STEP))
    steps = _step_list(pairs, step_scale)
    steps.append(_psf_size_step(scene, WIDTH_STEP * step_scale))
    if maria_free:
        steps += _mare_steps(scene, step_scale)
    return _bound(mean, steps, box.crop(j_full), outside)


def _psf_size_step(scene: OpticsScene, h: float) -> Step:
    """The PSF size's step, one-sided where the kernel's size (a jump of its truncated
    wings) changes across a central step."""

    def size(s: float) -> int:
        return int(optics_mod.psf_kernel(replace(scene, psf_size=s)).shape[0])

    k0 = size(scene.psf_size)
    up, down = size(scene.psf_size + 2 * h) == k0, size(scene.psf_size - 2 * h) == k0
    if up and down:
        return Step("psf_size", h)
    return Step("psf_size", h, "forward" if up else "backward")


# ------------------------------------------------------------------ the suites' table


@contextmanager
def recording(module: ModuleType, name: str) -> Iterator[list[Any]]:
    """Record the scenes a suite's module renders through its global ``name``."""
    original = getattr(module, name)
    seen: list[Any] = []

    def wrapper(scene: Any, rng: np.random.Generator) -> Any:
        seen.append(scene)
        return original(scene, rng)

    setattr(module, name, wrapper)
    try:
        yield seen
    finally:
        setattr(module, name, original)


@dataclass(frozen=True)
class Suite:
    """A robustness suite: its module, the renderer it calls, its table and bounds."""

    name: str
    module: ModuleType
    renderer: str
    not_met: Mapping[tuple[str, str, str], float]
    bound: Mapping[str, float]
    errors: Callable[[str, str, str], list[float]]
    frame_bound: Callable[[Any, float], Bound]
    context: tuple[tuple[str, str, str], ...]
    #: the bound with the maria unknown too (None: not built for this renderer)
    free_bound: Callable[[Any, float], Bound] | None = None


@dataclass(frozen=True)
class Row:
    """One case: errors and bounds of its frames (px), the verdict."""

    suite: str
    case: tuple[str, str, str]
    bound: float
    errors: tuple[float, ...]
    bounds: tuple[Bound, ...]
    halved: float  # the worst frame's worst-axis std at half the steps / at the steps
    #: with the maria unknown (empty: not computed), and its h/2 ratio on the worst frame
    free: tuple[Bound, ...] = ()
    free_halved: float = math.nan

    @property
    def worst(self) -> int:
        return int(np.argmax(self.errors))

    @property
    def p_any(self) -> float:
        return any_miss_probability([b.cov for b in self.bounds], self.bound)

    @property
    def max_std(self) -> float:
        return max(b.std for b in self.bounds)

    def p_any_known(self, *names: str) -> float:
        """P(miss) with the parameters ``names`` known on every frame."""
        return any_miss_probability([b.known(*names) for b in self.bounds], self.bound)

    @property
    def verdict(self) -> str:
        return _verdict(self.p_any, self.max_std, self.bound)

    @property
    def p_free(self) -> float:
        """P(miss) with every mare's parameters unknown too."""
        return any_miss_probability([b.cov for b in self.free], self.bound)

    @property
    def verdict_free(self) -> str:
        return _verdict(self.p_free, max(b.std for b in self.free), self.bound)


def _verdict(p_any: float, max_std: float, bound: float) -> str:
    noise = p_any >= NOISE_LIMITED_P or max_std > bound / 3.0
    return "noise-limited" if noise else "bias"


def conditioning(fim: F64) -> float:
    """The condition number of the Fisher matrix scaled to a unit diagonal (the matrix
    :func:`centre_covariance` inverts, zero rows dropped)."""
    d = np.sqrt(np.maximum(np.diag(fim), 0.0))
    keep = d > 1e-12 * d.max()
    ev = np.linalg.eigvalsh(fim[np.ix_(keep, keep)] / np.outer(d[keep], d[keep]))
    return float(ev[-1] / ev[0]) if ev[0] > 0 else math.inf


def case_scenes(suite: Suite, case: tuple[str, str, str]) -> tuple[list[float], list[Any]]:
    """The suite's errors (px) on its frames of ``case`` (kind, phase, mode) and their
    scenes."""
    kind, phase, mode = case
    with recording(suite.module, suite.renderer) as scenes:
        errs = suite.errors(mode, kind, phase)
    if len(scenes) < len(errs):
        raise RuntimeError(f"{suite.name} {case}: {len(scenes)} scenes for {len(errs)} errors")
    return errs, scenes[len(scenes) - len(errs) :]  # the tracker's lock frame is not scored


def measure(suite: Suite, case: tuple[str, str, str]) -> Row:
    """Run the suite's own frames of ``case`` (kind, phase, mode) and bound each."""
    errs, scenes = case_scenes(suite, case)
    bounds = tuple(suite.frame_bound(sc, 1.0) for sc in scenes)
    w = int(np.argmax(errs))
    halved = suite.frame_bound(scenes[w], 0.5).std / bounds[w].std
    return Row(suite.name, case, suite.bound[case[1]], tuple(errs), bounds, halved)


def measure_free(suite: Suite, case: tuple[str, str, str]) -> Row | None:
    """As :func:`measure` plus the maria-unknown bound of every frame (None: no frame of
    the case has maria, or the suite's renderer has no maria-free bound). The known
    bound's h/2 is not recomputed here (nan: the plain table has it)."""
    errs, scenes = case_scenes(suite, case)
    if suite.free_bound is None or not any(sc.maria for sc in scenes):
        return None
    bounds = tuple(suite.frame_bound(sc, 1.0) for sc in scenes)
    free = tuple(suite.free_bound(sc, 1.0) for sc in scenes)
    w = int(np.argmax(errs))
    free_halved = suite.free_bound(scenes[w], 0.5).std / free[w].std
    b = suite.bound[case[1]]
    return Row(suite.name, case, b, tuple(errs), bounds, math.nan, free, free_halved)


def _render_free(scene: Scene, step_scale: float) -> Bound:
    return render_bound(scene, step_scale, maria_free=True)


def _optics_free(scene: OpticsScene, step_scale: float) -> Bound:
    return optics_bound(scene, step_scale, maria_free=True)


def suites() -> tuple[Suite, ...]:
    """The three suites (imported here: they import the detector)."""
    from . import test_robustness as rob
    from . import test_robustness_optics as opt
    from . import test_robustness_tracking as trk

    return (
        Suite(
            "robust",
            rob,
            "render",
            rob.NOT_MET,
            rob.BOUND,
            lambda m, k, p: rob.errors(m, k, p),
            render_bound,
            (
                ("maria", "full", "640x480"),
                ("under", "full", "640x480"),
                ("under", "crescent", "640x480"),
                ("gradient", "half", "1296x972"),
                ("maria", "half", "2592x1944"),
            ),
            _render_free,
        ),
        Suite(
            "tracking",
            trk,
            "render",
            trk.NOT_MET,
            rob.BOUND,
            trk.tracked_errors,
            render_bound,
            (("maria", "half", "640x480"), ("under", "gibbous", "1296x972")),
            _render_free,
        ),
        Suite(
            "optics",
            opt,
            "render_optics",
            opt.NOT_MET,
            opt.BOUND,
            lambda m, k, p: opt.errors(m, cast(Psf, k), p),
            optics_bound,
            (("defocus", "full", "640x480"), ("moffat", "half", "640x480")),
            _optics_free,
        ),
    )


#: the parameters a prior could give the detector: the radius (camera model), the Sun
KNOWN_R = ("radius",)
KNOWN_RS = ("radius", "sun_phase", "sun_limb")

HEADER = (
    f"{'suite':>8} {'kind':>14} {'phase':>8} {'mode':>9} {'bound':>5} {'max err':>7} "
    f"{'crlb@w':>6} {'rms@w':>6} {'err/cr':>6} {'crlbmax':>7} {'P(miss)':>7} {'h/2':>5} "
    f"{'crlb|r':>6} {'P|r':>7} {'crlb|rs':>7} {'P|rs':>7}  verdict"
)


def format_row(r: Row) -> str:
    """One line of the table (px; P(miss) the chance per run of the case)."""
    b = r.bounds[r.worst]
    kind, phase, mode = r.case
    return (
        f"{r.suite:>8} {kind:>14} {phase:>8} {mode:>9} {r.bound:5.1f} {max(r.errors):7.3f} "
        f"{b.std:6.3f} {b.rms:6.3f} {max(r.errors) / b.std:6.1f} {r.max_std:7.3f} "
        f"{r.p_any:7.1e} {r.halved:5.2f} {worst_axis_std(b.known(*KNOWN_R)):6.3f} "
        f"{r.p_any_known(*KNOWN_R):7.1e} {worst_axis_std(b.known(*KNOWN_RS)):7.3f} "
        f"{r.p_any_known(*KNOWN_RS):7.1e}  {r.verdict}"
    )


FREE_HEADER = (
    f"{'suite':>8} {'kind':>14} {'phase':>8} {'mode':>9} {'bound':>5} {'max err':>7} "
    f"{'crlb@w':>6} {'crlbmax':>7} {'P(miss)':>7} {'free@w':>6} {'freemax':>7} "
    f"{'P|free':>7} {'h/2':>5} {'cond':>7}  {'verdict':>13} {'verdict|free':>13}"
)


def format_free_row(r: Row) -> str:
    """One line of the maria-unknown table (px): the maria-known bound of the worst
    frame and the case, then the maria-free one, its h/2 ratio on the worst frame and
    the largest condition number of the frames' scaled Fisher matrices."""
    w = r.worst
    kind, phase, mode = r.case
    free_max = max(b.std for b in r.free)
    cond = max(conditioning(b.fim) for b in r.free)
    return (
        f"{r.suite:>8} {kind:>14} {phase:>8} {mode:>9} {r.bound:5.1f} {max(r.errors):7.3f} "
        f"{r.bounds[w].std:6.3f} {r.max_std:7.3f} {r.p_any:7.1e} {r.free[w].std:6.3f} "
        f"{free_max:7.3f} {r.p_free:7.1e} {r.free_halved:5.2f} {cond:7.1e}  "
        f"{r.verdict:>13} {r.verdict_free:>13}"
    )


USAGE = "usage: crlb [--maria-free] [--modes MODE[,MODE...]] [SUITE...]"


def _parse(args: list[str]) -> tuple[bool, set[str] | None, list[str]] | str:
    """(maria_free, modes or None for all, suite names), or an error line."""
    free, modes, names = False, None, []
    it = iter(args)
    for a in it:
        if a == "--maria-free":
            free = True
        elif a == "--modes" or a.startswith("--modes="):
            val = a.partition("=")[2] if "=" in a else next(it, "")
            modes = {m for m in val.split(",") if m}
            if not modes:
                return "--modes needs a comma-separated list of modes, e.g. 640x480,1296x972"
        elif a.startswith("-"):
            return f"unknown option {a} ({USAGE})"
        else:
            names.append(a)
    return free, modes, names


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table for the suites named (default all three); ``--maria-free``: the
    table with every mare's parameters unknown too (cases with maria only); ``--modes``:
    only the cases of those camera modes."""
    parsed = _parse(list(sys.argv[1:] if argv is None else argv))
    if isinstance(parsed, str):
        print(f"error: {parsed}", file=sys.stderr)
        return 2
    free, modes, args = parsed
    chosen = [s for s in suites() if not args or s.name in args]
    if args and len(chosen) != len(args):
        print(f"error: suites are {', '.join(s.name for s in suites())}", file=sys.stderr)
        return 2
    if free:
        return _main_free(chosen, modes)
    print(
        "crlb@w: the worst frame's CRLB std (px, worst axis); rms@w: its sqrt(trace); "
        "crlbmax: the largest over the case's frames;\nP(miss): chance an efficient "
        "unbiased estimator misses the bound on >= 1 of the case's frames; h/2: crlb@w "
        "at half the steps / crlb@w;\ncrlb|r, P|r: crlb@w and P(miss) with the radius "
        "known (the camera model's, a radius prior); crlb|rs, P|rs: with the radius and "
        "the Sun's direction known (the ephemeris);\nverdict: on crlbmax and P(miss), "
        "every nuisance unknown"
    )
    print(HEADER, flush=True)
    for s in chosen:
        for case in _cases(s.not_met, modes):
            print(format_row(measure(s, case)), flush=True)
    print("in bound, for context:")
    for s in chosen:
        for case in _cases(s.context, modes):
            if case not in s.not_met:
                print(format_row(measure(s, case)), flush=True)
    return 0


def _cases(cases: Iterable[tuple[str, str, str]], modes: set[str] | None) -> list[Case]:
    return [c for c in cases if modes is None or c[2] in modes]


def _main_free(chosen: Sequence[Suite], modes: set[str] | None) -> int:
    print(
        "crlb@w, crlbmax, P(miss): the maria known (as the plain table); free@w, freemax, "
        "P|free: every mare's centre, radius and albedo unknown too;\nh/2: free@w at half "
        "the steps / free@w; cond: the largest condition number of the frames' scaled "
        "Fisher matrices; cases without maria are left out; optics: its 4 maria "
        "unknown, its 60 craters known",
        flush=True,
    )
    print(FREE_HEADER, flush=True)
    for s in chosen:
        for case in _cases(s.not_met, modes):
            row = measure_free(s, case)
            if row is not None:
                print(format_free_row(row), flush=True)
    print("in bound, for context:")
    for s in chosen:
        for case in _cases(s.context, modes):
            row = None if case in s.not_met else measure_free(s, case)
            if row is not None:
                print(format_free_row(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
