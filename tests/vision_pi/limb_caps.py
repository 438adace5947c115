"""A Moon's centre from the pixels of a band around its (lit) limb, with the maria as
caps on the sphere fitted jointly with the limb (see :func:`fit_limb_caps`).

Test-only (scipy; seconds to tens of seconds a frame): session 18's question (branch
``caps``, docs/vision.md): can a model whose maria are few, shared, geometric
parameters (the model the CRLB with the maria unknown assumes) find the limb where
per-ray, per-sector and per-knot albedo models (sessions 8, 12, 14) could not? Not
used by the detector.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from .limb_pixels import pixel_image, polar_box

FloatArray = NDArray[np.float64]
Law = Literal["minnaert", "lunar_lambert"]

SUPERSAMPLE = 4
MINNAERT_MAX = 1.6
SIGMA_MAX = 3.5  # px, the fitted blur's upper bound (the rendered reach is 4 of it)


@dataclass(frozen=True)
class Cap:
    """A dark cap on the sphere: centre (unit vector, z towards the observer),
    angular radius (rad), albedo relative to the highlands."""

    centre: tuple[float, float, float]
    radius: float
    albedo: float


@dataclass(frozen=True)
class LimbCapsFit:
    """Result of :func:`fit_limb_caps`: centre, radius, blur sigma (px), phase and lit
    direction (rad), the law's parameter, the caps fitted (those that touch the band;
    albedo from the linear solve), pixels used, RMS residual (DN), evaluations."""

    u: float
    v: float
    radius: float
    sigma: float
    phase: float
    lit_direction: float
    law_k: float
    caps: tuple[Cap, ...]
    pixels: int
    rms_dn: float
    evaluations: int


def _tangent_basis(c: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit vectors orthogonal to the unit vector ``c`` and to each other."""
    ref = np.array([0.0, 0.0, 1.0]) if abs(c[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(c, ref)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(c, e1)


def _cap_weight(
    x: FloatArray, y: FloatArray, z: FloatArray, c: FloatArray, radius: float, rim: float
) -> FloatArray:
    """The cap's weight (1 inside, smoothstep over the rim of ``rim`` rad, 0 outside)
    at the sphere points (x, y, z), as tests/vision_pi/render.py's ``Mare``."""
    d = np.arccos(np.clip(x * c[0] + y * c[1] + z * c[2], -1.0, 1.0))
    s = np.clip((radius - d) / rim + 0.5, 0.0, 1.0)
    return np.asarray(s * s * (3.0 - 2.0 * s))


def fit_limb_caps(
    image: NDArray[np.generic],
    start: tuple[float, float, float],
    sigma: float,
    caps: Sequence[Cap],
    law: Law,
    law_k: float,
    phase: float = 0.0,
    lit_direction: float = 0.0,
    law_free: bool = False,
    sun_free: bool | None = None,
    caps_free: bool = True,
    rim: float = 0.04,
    half_arc: float = math.radians(80.0),
    saturation: float = math.inf,
    max_nfev: int = 60,
) -> LimbCapsFit | None:
    """Least-squares fit of the pixels 3 sigma + 3 px inside to 3 sigma + 3 px outside
    the ``start`` circle (u, v, r) (a partial Moon's within ``half_arc`` of the lit
    direction; a full Moon's, ``phase`` 0, all round), below ``saturation``, by

        sky plane + G_sigma * [pixel box] * [B x S(mu0, mu) x (1 - sum_j (1 - A_j) cap_j)]

    S the lunar-Lambert or Minnaert law (parameter ``law_k``, free if ``law_free``;
    Minnaert clipped at 1.6 as the renderer clips), each cap_j a cap on the sphere
    (centre: two tangent angles; angular radius) with a soft rim of ``rim`` rad (known).
    Only the caps of ``caps`` that reach the rendered annulus are kept. Nonlinear: u, v,
    r, sigma, (phase and lit direction if ``sun_free``, default: a partial Moon), (the
    law's parameter), the caps' geometry (if ``caps_free``); linear (variable
    projection): B, B (1 - A_j) and the sky plane. Rendered on 4 x 4 samples a pixel
    with the limb anti-aliased over a sample, averaged and blurred by a Gaussian of
    sigma. Started at ``start``, ``sigma`` and the given caps. None if too few pixels."""
    img = np.asarray(image, dtype=np.float64)
    h, w = img.shape
    cu, cv, r = start
    full = phase < 1e-6
    if sun_free is None:
        sun_free = not full
    sig0 = float(np.clip(sigma, 0.3, SIGMA_MAX - 0.1))
    band = 3.0 * sig0 + 3.0
    reach = band + 4.0 * SIGMA_MAX + 3.0
    x0, y0, gx, gy, dist, ang = polar_box((h, w), start, reach, lit_direction)
    bw, bh = gx.size, gy.size
    sel = (np.abs(dist - r) < band) & (full | (np.abs(ang) < half_arc))
    sel &= img[y0 : y0 + bh, x0 : x0 + bw] < saturation
    iy, ix = np.nonzero(sel)
    n = int(ix.size)
    if n < 40:
        return None
    y = img[iy + y0, ix + x0]
    s = SUPERSAMPLE
    sub = (np.arange(s) + 0.5) / s - 0.5
    xs = (gx[:, None] + sub[None, :]).ravel()
    ys = (gy[:, None] + sub[None, :]).ravel()
    # the samples that can reach a fitted pixel through the blur: an annulus (and,
    # for a partial Moon, the lit side's sector widened by the reach)
    sx_d = np.hypot(xs[None, :] - cu, ys[:, None] - cv)
    keep = np.abs(sx_d - r) < band + 4.0 * SIGMA_MAX + 2.0
    if not full:
        sa = np.arctan2(ys[:, None] - cv, xs[None, :] - cu) - lit_direction
        sa = (sa + math.pi) % (2.0 * math.pi) - math.pi
        keep &= np.abs(sa) < half_arc + (band + 4.0 * SIGMA_MAX + 2.0) / max(r - band, 1.0)
    fidx = np.flatnonzero(keep.ravel())
    kyy, kxx = np.divmod(fidx, xs.size)
    sxs, sys_ = xs[kxx], ys[kyy]
    py, px = iy, ix
    sky_cols = np.column_stack([np.ones(n), (ix + x0 - cu) / (r + 1.0), (iy + y0 - cv) / (r + 1.0)])

    # the caps that reach the annulus (a rim and a margin wider than given)
    def _sphere(u: float, v: float, rad: float) -> tuple[FloatArray, ...]:
        nx = (sxs - u) / rad
        ny = (sys_ - v) / rad
        rho2 = nx * nx + ny * ny
        return nx, ny, np.sqrt(np.clip(1.0 - rho2, 0.0, 1.0)), rho2

    nx0, ny0, z0, rho0 = _sphere(cu, cv, r)
    kept: list[Cap] = []
    for c in caps:
        cvec = np.asarray(c.centre, dtype=np.float64)
        cvec /= np.linalg.norm(cvec)
        wgt = _cap_weight(nx0, ny0, z0, cvec, c.radius + 0.1, rim)
        if np.any(wgt[rho0 < 1.0] > 0.0):
            kept.append(c)
    bases = [_tangent_basis(np.asarray(c.centre) / np.linalg.norm(c.centre)) for c in kept]
    nfev = [0]
    last: dict[str, FloatArray] = {}
    ncap = len(kept)
    i_law = 6 if sun_free else 4
    i_cap = i_law + (1 if law_free else 0)

    def columns(p: FloatArray) -> FloatArray:
        u, v, rad, sig = (float(q) for q in p[:4])
        a, th = (float(p[4]), float(p[5])) if sun_free else (phase, lit_direction)
        k = float(p[i_law]) if law_free else law_k
        nx, ny, z, rho2 = _sphere(u, v, rad)
        cover = np.clip((1.0 - np.sqrt(rho2)) * rad * s + 0.5, 0.0, 1.0)
        on = cover > 0.0
        sx, sy, sz = math.sin(a) * math.cos(th), math.sin(a) * math.sin(th), math.cos(a)
        mu0 = nx * sx + ny * sy + z * sz
        base = _law_value(mu0, z, on & (mu0 > 0.0), law, k) * cover
        terms = [base]
        for j in range(ncap):
            e1, e2 = bases[j]
            c0 = np.asarray(kept[j].centre, dtype=np.float64)
            c0 = c0 / np.linalg.norm(c0)
            if caps_free:
                q = i_cap + 3 * j
                cvec = c0 + float(p[q]) * e1 + float(p[q + 1]) * e2
                cvec /= np.linalg.norm(cvec)
                crad = float(p[q + 2])
            else:
                cvec, crad = c0, kept[j].radius
            terms.append(-base * _cap_weight(nx, ny, z, cvec, crad, rim))
        cols = []
        for t in terms:
            fine = np.zeros(bh * s * bw * s)
            fine[fidx] = t
            cols.append(pixel_image(fine, bh, bw, s, sig)[py, px])
        return np.column_stack([*cols, sky_cols])

    def residual(p: FloatArray) -> FloatArray:
        nfev[0] += 1
        a = columns(p)
        coef, *_ = np.linalg.lstsq(a, y, rcond=1e-10)
        last["coef"] = np.asarray(coef, dtype=np.float64)
        return np.asarray(a @ coef - y)

    p0: list[float] = [cu, cv, r, sig0]
    lo: list[float] = [cu - 4.0, cv - 4.0, 0.85 * r, 0.05]
    hi: list[float] = [cu + 4.0, cv + 4.0, 1.15 * r, SIGMA_MAX]
    scale: list[float] = [1.0, 1.0, 1.0, 0.5]
    if sun_free:
        p0 += [phase, lit_direction]
        lo += [0.0, lit_direction - 0.5]
        hi += [math.pi - 0.05, lit_direction + 0.5]
        scale += [0.1, 0.1]
    if law_free:
        kmin, kmax = (0.3, 1.2) if law == "minnaert" else (0.0, 1.0)
        p0 += [float(np.clip(law_k, kmin + 0.01, kmax - 0.01))]
        lo += [kmin]
        hi += [kmax]
        scale += [0.2]
    if caps_free:
        for c in kept:
            p0 += [0.0, 0.0, c.radius]
            lo += [-0.5, -0.5, 0.02]
            hi += [0.5, 0.5, 1.5]
            scale += [1.0 / r, 1.0 / r, 1.0 / r]
    pa = np.clip(np.array(p0), np.array(lo) + 1e-9, np.array(hi) - 1e-9)
    sc = np.array(scale)

    def res_q(qv: FloatArray) -> FloatArray:
        return residual(pa + qv * sc)

    sol = least_squares(
        res_q,
        np.zeros(pa.size),
        bounds=((np.array(lo) - pa) / sc, (np.array(hi) - pa) / sc),
        diff_step=0.02,
        max_nfev=max_nfev,
        xtol=1e-4,
        ftol=1e-7,
        x_scale=1.0,
    )
    p = pa + sol.x * sc
    residual(p)
    coef = last["coef"]
    bright = float(coef[0])
    fitted: list[Cap] = []
    for j, c in enumerate(kept):
        e1, e2 = bases[j]
        c0 = np.asarray(c.centre, dtype=np.float64) / np.linalg.norm(c.centre)
        if caps_free:
            q = i_cap + 3 * j
            cvec = c0 + p[q] * e1 + p[q + 1] * e2
            cvec /= np.linalg.norm(cvec)
            crad = float(p[q + 2])
        else:
            cvec, crad = c0, c.radius
        alb = 1.0 - float(coef[1 + j]) / bright if bright else math.nan
        fitted.append(Cap((float(cvec[0]), float(cvec[1]), float(cvec[2])), crad, alb))
    return LimbCapsFit(
        u=float(p[0]),
        v=float(p[1]),
        radius=float(p[2]),
        sigma=float(p[3]),
        phase=float(p[4]) if sun_free else phase,
        lit_direction=float(p[5]) if sun_free else lit_direction,
        law_k=float(p[i_law]) if law_free else law_k,
        caps=tuple(fitted),
        pixels=n,
        rms_dn=float(np.sqrt(np.mean(sol.fun**2))),
        evaluations=nfev[0],
    )


def _law_shading(
    nx: FloatArray, ny: FloatArray, law: Law, law_k: float, phase: float, lit: float
) -> FloatArray:
    """The law's shading (highlands, 0 off the disc or unlit) at normalised disc
    coordinates (nx, ny), sampled at the points (no anti-aliasing)."""
    rho2 = nx * nx + ny * ny
    z = np.sqrt(np.clip(1.0 - rho2, 0.0, 1.0))
    sx, sy, sz = math.sin(phase) * math.cos(lit), math.sin(phase) * math.sin(lit), math.cos(phase)
    mu0 = nx * sx + ny * sy + z * sz
    return _law_value(mu0, z, (rho2 < 1.0) & (mu0 > 0.0), law, law_k)


def _law_value(
    mu0: FloatArray, mu: FloatArray, lit: NDArray[np.bool_], law: Law, k: float
) -> FloatArray:
    """The law's reflectance at incidence and emission cosines ``mu0``, ``mu`` where
    ``lit`` (0 elsewhere): Minnaert ``mu0^k mu^(k-1)`` clipped at ``MINNAERT_MAX`` as the
    renderer clips, or lunar-Lambert ``k 2 mu0 / (mu0 + mu) + (1 - k) mu0``."""
    mu0c = np.where(lit, mu0, 0.0)
    if law == "minnaert":
        with np.errstate(divide="ignore", invalid="ignore"):
            val = mu0c**k * np.where(lit, np.maximum(mu, 1e-6), 1.0) ** (k - 1.0)
        val = np.minimum(np.nan_to_num(val, nan=0.0, posinf=MINNAERT_MAX), MINNAERT_MAX)
    else:
        val = k * 2.0 * mu0c / np.maximum(mu0c + mu, 1e-9) + (1.0 - k) * mu0c
    return np.asarray(np.where(lit, val, 0.0))


def _plane_cap(pts: FloatArray, towards: FloatArray) -> tuple[FloatArray, float, float] | None:
    """The small circle through the sphere points ``pts`` (n, 3): the least-squares
    plane's normal (on ``towards``' side), its angular radius and the points' RMS
    distance from the plane; None if too few points, collinear or the plane misses
    the sphere."""
    if pts.shape[0] < 8:
        return None
    c0 = pts.mean(axis=0)
    _, sv, vt = np.linalg.svd(pts - c0, full_matrices=False)
    normal = vt[2] if vt[2] @ towards >= 0 else -vt[2]
    d = float(normal @ c0)
    if sv[1] < 0.05 * sv[0] or not 0.0 < d < 1.0:
        return None
    return normal, math.acos(d), float(sv[2]) / math.sqrt(pts.shape[0])


def caps_from_image(
    image: NDArray[np.generic],
    circle: tuple[float, float, float],
    sigma: float,
    law: Law,
    phase: float = 0.0,
    lit_direction: float = 0.0,
    threshold: float = 0.8,
    min_px: int = 12,
    min_mu0: float = 0.2,
    split_rms: float = 0.02,
) -> tuple[list[Cap], float]:
    """Start caps (and the law's parameter) from the image. The disc inside the circle
    (u, v, r), sigma + 1 px clear of the limb and where the Sun's cosine is over
    ``min_mu0``, less a sky plane (fitted on an annulus outside the disc), is divided
    by the law's shading blurred by ``sigma`` (px); the law's parameter is the one of
    a grid that makes the ratio's 85th percentile flattest over rings of the emission
    cosine, and the ratio over its 90th percentile (the highlands) is the albedo. Its
    regions below ``threshold`` (4-connected, >= ``min_px`` px) each give one cap: the
    region's outline pixels that border valid highlands (not the cut near the limb)
    back-projected onto the sphere, and the plane through them (least squares) giving
    the cap's centre (its normal) and angular radius; an outline off its plane by more
    than ``split_rms`` (two maria merged) is split in two by 2-means of the region's
    points and each half fitted alone; with too few or collinear outline points, the
    region's area-weighted mean direction and the radius of a cap of its area. Albedo:
    the region's median. Returns (caps, law parameter)."""
    img = np.asarray(image, dtype=np.float64)
    h, w = img.shape
    cu, cv, r = circle
    sig = max(sigma, 0.3)
    pad = sig + 1.0
    out_r = r + 3.0 * sig + 3.0 + 12.0
    x0, y0 = max(0, math.floor(cu - out_r)), max(0, math.floor(cv - out_r))
    x1, y1 = min(w, math.ceil(cu + out_r) + 1), min(h, math.ceil(cv + out_r) + 1)
    gx = np.arange(x0, x1, dtype=np.float64)
    gy = np.arange(y0, y1, dtype=np.float64)
    dx = np.broadcast_to(gx[None, :] - cu, (gy.size, gx.size))
    dy = np.broadcast_to(gy[:, None] - cv, (gy.size, gx.size))
    dist = np.hypot(dx, dy)
    patch = img[y0:y1, x0:x1]
    ring = (dist > r + 3.0 * sig + 3.0) & (dist < out_r)
    if ring.sum() < 10:
        return [], math.nan
    a = np.column_stack([np.ones(int(ring.sum())), dx[ring], dy[ring]])
    sky_coef, *_ = np.linalg.lstsq(a, patch[ring], rcond=None)
    sky = sky_coef[0] + sky_coef[1] * dx + sky_coef[2] * dy
    nx, ny = dx / r, dy / r
    sx = math.sin(phase) * math.cos(lit_direction)
    sy = math.sin(phase) * math.sin(lit_direction)
    z = np.sqrt(np.clip(1.0 - nx * nx - ny * ny, 0.0, 1.0))
    mu0 = nx * sx + ny * sy + z * math.cos(phase)
    base = (dist < r - pad) & (mu0 > min_mu0)
    grid = np.linspace(0.5, 0.9, 9) if law == "minnaert" else np.linspace(0.3, 1.0, 8)
    rings = np.minimum((z * 6).astype(int), 5)
    best: tuple[float, float, FloatArray, NDArray[np.bool_]] | None = None
    for k in grid:
        shade = _law_shading(nx, ny, law, float(k), phase, lit_direction)
        shade = np.asarray(cv2.GaussianBlur(shade, (0, 0), sig), dtype=np.float64)
        valid = base & (shade > 0.05)
        if valid.sum() < 4 * min_px:
            return [], math.nan
        ratio = np.where(valid, (patch - sky) / np.where(valid, shade, 1.0), 0.0)
        lev = [
            np.percentile(ratio[valid & (rings == j)], 85.0)
            for j in range(6)
            if (valid & (rings == j)).sum() >= 20
        ]
        if len(lev) < 2 or min(lev) <= 0:
            continue
        cost = float(np.std(np.log(lev)))
        if best is None or cost < best[0]:
            best = (cost, float(k), ratio, valid)
    if best is None:
        return [], math.nan
    _, k_best, ratio, valid = best
    bright = float(np.percentile(ratio[valid], 90.0))
    if bright <= 0:
        return [], k_best
    alb = np.where(valid, ratio / bright, 1.0)
    alb = cv2.GaussianBlur(alb, (0, 0), 1.0)
    dark = (valid & (alb < threshold)).astype(np.uint8)
    count, labels = cv2.connectedComponents(dark, connectivity=4)
    high = valid & (alb >= threshold)
    nb = np.zeros_like(high)
    nb[1:, :] |= high[:-1, :]
    nb[:-1, :] |= high[1:, :]
    nb[:, 1:] |= high[:, :-1]
    nb[:, :-1] |= high[:, 1:]
    sphere = np.stack([nx, ny, z], axis=-1)
    inv_limb = ~base & (dist >= r - pad) & (dist < r)
    cut = np.zeros_like(inv_limb)  # valid pixels next to the band cut at the limb
    cut[1:, :] |= inv_limb[:-1, :]
    cut[:-1, :] |= inv_limb[1:, :]
    cut[:, 1:] |= inv_limb[:, :-1]
    cut[:, :-1] |= inv_limb[:, 1:]
    cut &= valid
    caps: list[Cap] = []

    def one(reg: NDArray[np.bool_], edge: NDArray[np.bool_]) -> tuple[Cap, float]:
        pts = sphere[reg]
        wts = 1.0 / np.maximum(z[reg], 0.05)
        mean = (pts * wts[:, None]).sum(axis=0)
        mean /= np.linalg.norm(mean)
        area = float(wts.sum()) / r**2
        centre, radius, rms = mean, math.acos(max(-1.0, 1.0 - area / (2.0 * math.pi))), 0.0
        pc = _plane_cap(sphere[edge], mean)
        if pc is not None:
            centre, radius, rms = pc
        on_cut = reg & cut
        if int(on_cut.sum()) >= 2:
            # a cap cut by the limb band: its innermost polar angle and its azimuthal
            # half-width where it meets the cut give the centre's polar angle (out to
            # 20 deg behind the limb) and radius; the centre on the cut's mid azimuth
            pol = np.arccos(np.clip(z[reg], -1.0, 1.0))
            th_in = float(pol.min())
            azc = np.arctan2(ny[on_cut], nx[on_cut])
            a0 = math.atan2(float(np.sin(azc).mean()), float(np.cos(azc).mean()))
            rel = (azc - a0 + math.pi) % (2.0 * math.pi) - math.pi
            half = 0.5 * float(rel.max() - rel.min()) + 0.5 / r
            th_cut = float(np.arccos(np.clip(z[on_cut], -1.0, 1.0)).mean())
            best_c: tuple[float, float] | None = None
            for thc in np.linspace(th_in + 0.03, math.radians(110.0), 80):
                rad_c = thc - th_in
                cd = (math.cos(rad_c) - math.cos(thc) * math.cos(th_cut)) / (
                    math.sin(thc) * math.sin(th_cut)
                )
                if abs(cd) > 1.0:
                    continue
                miss = abs(math.acos(cd) - half)
                if best_c is None or miss < best_c[0]:
                    best_c = (miss, float(thc))
            if best_c is not None:
                thc = best_c[1]
                centre = np.array(
                    [math.sin(thc) * math.cos(a0), math.sin(thc) * math.sin(a0), math.cos(thc)]
                )
                radius = thc - th_in
        c = (float(centre[0]), float(centre[1]), float(centre[2]))
        return Cap(c, float(radius), float(np.median(alb[reg]))), rms

    for lab in range(1, count):
        reg = labels == lab
        if int(reg.sum()) < min_px:
            continue
        cap, rms = one(reg, reg & nb)
        if rms > split_rms and int(reg.sum()) >= 4 * min_px:
            pts = sphere[reg].astype(np.float32)
            crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-4)
            _, lab2, _ = cv2.kmeans(pts, 2, None, crit, 3, cv2.KMEANS_PP_CENTERS)
            halves = np.zeros(reg.shape, dtype=np.int32)
            halves[reg] = lab2.ravel() + 1
            for q in (1, 2):
                sub = halves == q
                if int(sub.sum()) >= min_px:
                    caps.append(one(sub, sub & nb)[0])
            continue
        caps.append(cap)
    return caps, k_best


def fit_limb_caps_search(
    image: NDArray[np.generic],
    start: tuple[float, float, float],
    sigma: float,
    caps: Sequence[Cap],
    law: Law,
    law_k: float,
    noise_dn: float,
    phase: float = 0.0,
    lit_direction: float = 0.0,
    seeds: int = 8,
    rounds: int = 2,
    seed_polar: float = math.radians(85.0),
    seed_radius: float = 0.3,
    min_gain: float = 20.0,
    half_arc: float = math.radians(80.0),
    saturation: float = math.inf,
) -> tuple[LimbCapsFit | None, int]:
    """:func:`fit_limb_caps` (law parameter free) from ``caps``, then up to ``rounds``
    caps added at the limb greedily: each round fits the previous best with one more
    cap (centre ``seed_polar`` from the line of sight, radius ``seed_radius`` rad) at
    each of ``seeds`` position angles over the fitted arc (all round for a full Moon)
    and keeps the best if its chi^2 (residual sum of squares over ``noise_dn``^2, the
    noise at least 0.3 DN) drops by more than ``min_gain``. For the maria a start from
    the image cannot see: those within the blur zone of the limb. Returns the fit and
    the caps added."""
    kw = dict(
        phase=phase,
        lit_direction=lit_direction,
        law_free=True,
        half_arc=half_arc,
        saturation=saturation,
    )
    best = fit_limb_caps(image, start, sigma, caps, law, law_k, **kw)  # type: ignore[arg-type]
    if best is None:
        return None, 0
    var = max(noise_dn, 0.3) ** 2
    full = phase < 1e-6
    added = 0
    for _ in range(rounds):
        cur = best
        circle = (cur.u, cur.v, cur.radius)
        trial_best: LimbCapsFit | None = None
        for q in range(seeds):
            if full:
                az = cur.lit_direction + 2.0 * math.pi * q / seeds
            else:
                az = cur.lit_direction - half_arc + (q + 0.5) / seeds * 2.0 * half_arc
            seed = Cap(
                (
                    math.sin(seed_polar) * math.cos(az),
                    math.sin(seed_polar) * math.sin(az),
                    math.cos(seed_polar),
                ),
                seed_radius,
                0.9,
            )
            f = fit_limb_caps(
                image,
                circle,
                cur.sigma,
                [*cur.caps, seed],
                law,
                cur.law_k,
                **{**kw, "phase": cur.phase, "lit_direction": cur.lit_direction},  # type: ignore[arg-type]
            )
            if f is not None and (trial_best is None or f.rms_dn < trial_best.rms_dn):
                trial_best = f
        if trial_best is None:
            break
        gain = best.pixels * (best.rms_dn**2 - trial_best.rms_dn**2) / var
        if gain <= min_gain:
            break
        best, added = trial_best, added + 1
    return best, added
