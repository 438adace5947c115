"""The frame's own shading law, per sector of position angle, for the phase-bias model
of a faint partial Moon (pure, no I/O).

Why: below ``DetectorConfig.low_snr`` the limb points are a blurred step alone, with
no inner ramp to take up the profile's shape just inside the limb; so their outward
bias depends on that shape, and the shape depends on the shading law and on the
position angle psi from the lit direction. Under lunar-Lambert shading,
L 2 mu0 / (mu0 + mu) + (1 - L) mu0, the rim term's share grows towards the cusps (mu0 ->
0 there while the rim stays 2 L at mu = 0): the limb points move outward towards the
cusps. A Minnaert disc, mu0^k mu^(k - 1), has the same limb profile at every psi
(scaled by cos^k psi): its points do not. One fixed law in the model (L = 0.6) then
over-corrects the cusps of a Minnaert Moon and pulls the centre towards the lit limb
(under-exposed half Moons at 640x480: +0.24..+0.44 px along the lit direction, the
lunar-Lambert frames within +-0.03), and under-corrects a Lommel-Seeliger one.

What the frame tells: the model image is linear in L (L times the Lommel-Seeliger disc
plus (1 - L) times the Lambert disc), so in each sector of psi the least-squares fit
data = a I_LS + b I_Lambert + c over the disc's interior pixels (inside the limb's
blur zone, r - 2 sigma - 1 px, so the circle's own error does not enter) gives the
frame's L there, L = a / (a + b) held to [0, 1]; the sector's scale and the sky's
residual c are free (a uniform albedo change per sector does not move L). Thousands of
pixels take part (a 27 DN, r = 30 px disc under 2 DN of noise: each sector's L
within 0.1; the robustness suite's under-exposed r = 20 px frames: 0.1-0.3). The model
is then rendered with L interpolated in |psi| between the sectors' centres: its limb
profile follows the frame's at every position angle, whatever the law (the suite's
Minnaert Moons come out at 0.2-1.0 towards the sub-solar point and 0.0-0.5 towards the
cusps; lunar-Lambert ones at about their own L in every sector). Maria are not
modelled, but a mare covering part of a sector (which the free scale cannot take up)
is left out of its fit when it is seen: blocks of the residual darker than the noise
allows, and their neighbours (:func:`_highland_pixels`); a frame whose sectors' fits
over all their pixels misfit stays refused (the scope is the faint Moon, see
``DetectorConfig.phase_bias_law``).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.phase_bias import lit_disc_patch

FloatArray = NDArray[np.float64]

#: sector edges in |psi| (deg): three sectors over the lit half, each ~30 deg of the
#: limb (the rim's share changes smoothly with mu0 = sin(a) cos(psi) at the limb:
#: 1, 0.87, 0.5 at 0, 30, 60 deg)
SECTOR_EDGES_DEG = (0.0, 30.0, 60.0, 90.0)
#: fewest interior pixels for a sector's fit
MIN_SECTOR_PIXELS = 20
#: a sector whose fit leaves a residual rms above this many pixel-noise sigmas is not
#: described by the law family (maria, cloud): no sector law then. A mare of albedo
#: 0.5 over a tenth of a sector at the under-exposed frames' snr ~12 per pixel gives
#: ~2; the law family's own misfit on mare-free frames (the circle's and the blur's
#: errors) reaches 1.25 on the robustness suite's under-exposed Moons.
MAX_MISFIT = 1.5
#: side (px) of the square blocks over which the residual is averaged to find maria: a
#: mare of angular radius 0.25-0.5 rad is >= 0.5 r across face-on (8 px at the smallest
#: radii, r ~ 16 px), so it fills whole 4 x 4 blocks, whose mean residual has a
#: quarter of a pixel's noise (foreshortened near the limb it is narrower: there its
#: edge blocks are partly filled and only the deeper part is found)
BLOCK_PX = 4
#: a block whose mean residual lies more than this many of its own noise sigmas
#: (pixel noise / sqrt(pixels in it)) BELOW the fit is taken for a mare and left out of
#: the sector's fit; one-sided, as maria (albedo 0.45-0.6 of the highlands, and real
#: ones ~0.5-0.7) are only darker, so the brighter highlands set the law. Pure noise
#: reaches -4 sigma in 3e-5 of the blocks
MARE_SIGMAS = 4.0
#: refits with the maria left out (the first fit is pulled down by them; each refit
#: finds more of the mare's faint part)
MARE_PASSES = 3
#: blocks next to a mare's taken for it too (this many rings): its edge (the rim's
#: 0.04 rad and the blocks it crosses) leaves the edge blocks only partly dark, a
#: fringe below the threshold yet darker than the law
MARE_DILATE = 1
_RING = np.ones((3, 3), dtype=np.uint8)
#: a sector whose highland pixels (maria left out) leave L uncertain by more than this
#: (1 sigma from the pixel noise) is dropped, as one with too few pixels is: L spans
#: [0, 1], so +-0.5 says nothing of the law (a mare over the sector's limb leaves its
#: interior, where the Lommel-Seeliger and Lambert discs differ by little more than
#: a scale: sigma 1-2.5 there; whole 30 deg sectors of the r = 30 px disc at 27 DN: 0.1-0.2)
MAX_LAW_SIGMA = 0.5


def _highland_pixels(
    a: FloatArray, d: FloatArray, by: NDArray[np.intp], bx: NDArray[np.intp], noise: float
) -> NDArray[np.bool_]:
    """The pixels of a sector's fit (design ``a``, data ``d`` DN) that are not in a
    mare: those of blocks (ids ``by``, ``bx`` per pixel) whose mean residual is not
    :data:`MARE_SIGMAS` block-noise sigmas below the fit to the pixels kept so far
    (:data:`MARE_PASSES` refits). Why blocks: a mare's albedo step at the faint
    Moon's snr ~12-25 per pixel, times its shading (small towards the terminator),
    hides in a pixel's noise yet moves the sector's L; it is a large coherent area, so
    the mean over a block lifts it above the noise by sqrt(block pixels). A mare
    covering a whole sector is a uniform albedo change there, which the free scale
    takes up: the law is only moved by a partial one, whose edge the fit sees."""
    keep = np.ones(d.size, dtype=bool)
    if not math.isfinite(noise):
        return keep
    by = by - by.min()
    bx = bx - bx.min()
    grid = (int(by.max()) + 1, int(bx.max()) + 1)
    block = by * grid[1] + bx
    count = np.bincount(block, minlength=grid[0] * grid[1]).astype(np.float64)
    for _ in range(MARE_PASSES):
        coef, *_ = np.linalg.lstsq(a[keep], d[keep], rcond=None)
        total = np.bincount(block, weights=d - a @ coef, minlength=count.size)
        dark = (total < -MARE_SIGMAS * noise * np.sqrt(count)).reshape(grid).astype(np.uint8)
        # with its 8 neighbours, MARE_DILATE rings (beyond the grid: nothing dark)
        mare = cv2.dilate(dark, _RING, iterations=MARE_DILATE, borderType=cv2.BORDER_CONSTANT)
        new = np.asarray(mare).reshape(-1)[block] == 0
        if np.array_equal(new, keep) or int(np.count_nonzero(new)) < MIN_SECTOR_PIXELS:
            break
        keep = new
    return keep


def _law_sigma(a: FloatArray, coef: NDArray[np.floating], noise: float) -> float:
    """The 1-sigma uncertainty of L = a0 / (a0 + a1) from the fit ``coef`` of design
    ``a`` under ``noise`` DN of white pixel noise (the fit's covariance propagated)."""
    total = float(coef[0] + coef[1])
    grad = np.array([coef[1], -coef[0], 0.0]) / total**2
    cov = np.linalg.pinv(a.T @ a) * noise**2
    return float(np.sqrt(max(0.0, float(grad @ cov @ grad))))


@dataclass(frozen=True)
class SectorLaw:
    """The lunar-Lambert L fitted per sector: the sectors' centres ``psi`` (rad, |psi|
    from the lit direction, increasing) and their ``law_l`` (in [0, 1])."""

    psi: FloatArray
    law_l: FloatArray

    def at(self, psi: FloatArray) -> NDArray[np.float32]:
        """L at position angles ``psi`` (rad from the lit direction, any sign):
        linear in |psi| between the sectors' centres, constant beyond."""
        return np.interp(np.abs(psi), self.psi, self.law_l).astype(np.float32)


def _offsets(
    x0: int, y0: int, shape: tuple[int, int], circle: tuple[float, float, float]
) -> tuple[FloatArray, FloatArray]:
    """Per pixel of a patch at (x0, y0) of ``shape`` (h, w): its offset (dx, dy) px from
    the circle's centre, as a row and a column that broadcast to ``shape``."""
    cu, cv, _ = circle
    dx = (np.arange(x0, x0 + shape[1], dtype=np.float64) - cu)[None, :]
    dy = (np.arange(y0, y0 + shape[0], dtype=np.float64) - cv)[:, None]
    return dx, dy


def _abs_psi(dx: FloatArray, dy: FloatArray, theta: float) -> FloatArray:
    """|position angle| (rad, in [0, pi]) of the offsets (dx, dy) from ``theta``."""
    d = np.arctan2(dy, dx) - theta
    return np.asarray(np.abs(np.remainder(d + math.pi, 2.0 * math.pi) - math.pi))


def _pixel_noise(data: NDArray[np.float32], sel: NDArray[np.bool_]) -> float:
    """The pixel noise (DN) within the region ``sel`` of ``data``: 1.4826 MAD of the
    differences of horizontal neighbours both in it, over sqrt 2 (the disc's smooth
    shading cancels in a neighbour difference; read and shot noise do not)."""
    diff = (data[:, 1:] - data[:, :-1])[sel[:, 1:] & sel[:, :-1]].astype(np.float64)
    if diff.size < 2:
        return math.inf
    med = float(np.median(diff))
    return max(1e-6, 1.4826 * float(np.median(np.abs(diff - med))) / math.sqrt(2.0))


def fit_sector_law(
    signal: NDArray[np.float32],
    circle: tuple[float, float, float],
    theta: float,
    phase: float,
    psf: float,
    cov: tuple[float, float, float] | None = None,
    kernel: FloatArray | None = None,
) -> SectorLaw | None:
    """The frame's lunar-Lambert L per sector of :data:`SECTOR_EDGES_DEG` from the
    sky-subtracted ``signal`` (DN): the Lommel-Seeliger (L = 1) and Lambert (L = 0)
    discs of ``circle`` (u, v, r px), lit direction ``theta`` (rad), ``phase`` (rad),
    blurred by ``psf`` px, ``cov`` or ``kernel`` (as :func:`lit_disc_patch`), fitted as
    a I_LS + b I_Lambert + c to the lit interior pixels (within r - 2 psf - 1 px of the
    centre) of each sector. None if no sector has :data:`MIN_SECTOR_PIXELS` or a
    positive brightness, or if any sector's fit leaves more than :data:`MAX_MISFIT`
    pixel-noise sigmas (:func:`_pixel_noise`) of residual rms."""
    shape = (int(signal.shape[0]), int(signal.shape[1]))
    x0, y0, ls = lit_disc_patch(shape, circle, theta, phase, psf, law_l=1.0, cov=cov, kernel=kernel)
    _, _, lam = lit_disc_patch(shape, circle, theta, phase, psf, law_l=0.0, cov=cov, kernel=kernel)
    if ls.size == 0:
        return None
    dx, dy = _offsets(x0, y0, ls.shape, circle)
    inner = (np.hypot(dx, dy) < circle[2] - 2.0 * psf - 1.0) & ((ls > 0) | (lam > 0))
    data = signal[y0 : y0 + ls.shape[0], x0 : x0 + ls.shape[1]]
    iy, ix = np.nonzero(inner)
    apsi = np.full(ls.shape, math.inf)
    apsi[iy, ix] = _abs_psi(dx[0, ix], dy[iy, 0], theta)
    centres, laws = [], []
    for lo, hi in itertools.pairwise(SECTOR_EDGES_DEG):
        sel = inner & (apsi >= math.radians(lo)) & (apsi < math.radians(hi))
        n = int(np.count_nonzero(sel))
        if n < MIN_SECTOR_PIXELS:
            continue
        sy, sx = np.nonzero(sel)
        a = np.stack([ls[sel], lam[sel], np.ones(n, dtype=np.float32)], axis=1).astype(np.float64)
        d = data[sel].astype(np.float64)
        noise = _pixel_noise(data, sel)
        coef, *_ = np.linalg.lstsq(a, d, rcond=None)
        misfit = float(np.sqrt(np.mean((d - a @ coef) ** 2)))
        if misfit > MAX_MISFIT * noise:
            return None
        if not float(coef[0] + coef[1]) > 0:
            continue
        # the guards above are on all the sector's pixels (a frame or a sector they
        # refuse stays refused); below them a mare still moves L: L from the pixels
        # outside maria, if these still determine it
        keep = _highland_pixels(a, d, sy // BLOCK_PX, sx // BLOCK_PX, noise)
        if not keep.all():
            coef, *_ = np.linalg.lstsq(a[keep], d[keep], rcond=None)
        total = float(coef[0] + coef[1])
        if not total > 0:
            continue
        if not keep.all() and _law_sigma(a[keep], coef, noise) > MAX_LAW_SIGMA:
            continue  # the highlands left do not determine L: no law from this sector
        laws.append(min(1.0, max(0.0, float(coef[0]) / total)))
        centres.append(math.radians(0.5 * (lo + hi)))
    if not laws:
        return None
    return SectorLaw(np.array(centres), np.array(laws))


def sector_law_patch(
    shape: tuple[int, int],
    circle: tuple[float, float, float],
    theta: float,
    phase: float,
    psf: float,
    law: SectorLaw,
    cov: tuple[float, float, float] | None = None,
    band: tuple[float, float] | None = None,
    kernel: FloatArray | None = None,
) -> tuple[int, int, NDArray[np.float32]]:
    """:func:`lit_disc_patch` with the lunar-Lambert L of ``law`` at each pixel's
    position angle: L(psi) I_LS + (1 - L(psi)) I_Lambert (both blurred: L varies slowly
    against the blur, so mixing after the blur is mixing before it, to within the
    blur's reach over ~30 deg of the limb)."""
    x0, y0, ls = lit_disc_patch(
        shape, circle, theta, phase, psf, law_l=1.0, cov=cov, band=band, kernel=kernel
    )
    _, _, lam = lit_disc_patch(
        shape, circle, theta, phase, psf, law_l=0.0, cov=cov, band=band, kernel=kernel
    )
    if ls.size == 0:
        return x0, y0, ls
    out = lam.copy()
    iy, ix = np.nonzero((ls != 0) | (lam != 0))  # the band's pixels only
    if iy.size:
        dx, dy = _offsets(x0, y0, ls.shape, circle)
        weight = law.at(_abs_psi(dx[0, ix], dy[iy, 0], theta))
        out[iy, ix] = weight * ls[iy, ix] + (1.0 - weight) * lam[iy, ix]
    return x0, y0, out
