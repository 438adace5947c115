"""The sky under a window (DN): a plane or quadratic fitted robustly to tile medians
(:func:`fit_sky`), its noise, and the check that a carried sky still fits
(:func:`_ring_drift`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.frame import Frame, Window
from skyhold.vision_pi.order_stats import _median

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SkyModel:
    """The sky under a window: a plane or a quadratic in the window's normalised
    coordinates X = (u - w/2) / (w/2), Y = (v - h/2) / (h/2) (DN), and the pixel noise
    (DN, 1.4826 x the median absolute deviation inside the sky tiles). ``x0, y0``: the
    window's top-left pixel in the frame (so a tracker can reuse the sky on the next,
    slightly moved window: :meth:`covers`, :meth:`surface_on`)."""

    coef: FloatArray
    width: int
    height: int
    noise: float
    tiles: int
    sky_tiles: int
    x0: int = 0
    y0: int = 0

    def surface(self) -> NDArray[np.float32]:
        """The sky level at every pixel of the window, (height, width) float32."""
        return self.surface_on(self.x0, self.y0, self.width, self.height)

    def surface_on(self, x0: int, y0: int, width: int, height: int) -> NDArray[np.float32]:
        """The sky level on the frame's window at (x0, y0) of ``width`` x ``height``
        px (the same surface, so extrapolated beyond the fitted window)."""
        c = self.coef.astype(np.float32)
        sx, sy = max(1.0, self.width / 2), max(1.0, self.height / 2)
        x = (np.arange(width, dtype=np.float32) + np.float32(x0 - self.x0 - self.width / 2)) / (
            np.float32(sx)
        )
        y = (np.arange(height, dtype=np.float32) + np.float32(y0 - self.y0 - self.height / 2)) / (
            np.float32(sy)
        )
        col = c[0] + c[1] * x
        row = c[2] * y
        if c.size == 6:
            col = col + c[3] * x * x
            row = row + c[5] * y * y
            out = col[None, :] + row[:, None] + c[4] * (y[:, None] * x[None, :])
        else:
            out = col[None, :] + row[:, None]
        return np.asarray(out, dtype=np.float32)

    def covers(self, win: Window, margin: float = 0.1) -> bool:
        """Whether ``win`` lies within the fitted window grown by ``margin`` of its
        size on every side (a small extrapolation of the surface)."""
        mx, my = margin * self.width, margin * self.height
        return (
            win.x0 >= self.x0 - mx
            and win.y0 >= self.y0 - my
            and win.x1 <= self.x0 + self.width + mx
            and win.y1 <= self.y0 + self.height + my
        )

    @property
    def centre_level(self) -> float:
        """The sky level at the window's centre (DN)."""
        return float(self.coef[0])


def _ring_drift(gray: Frame, surface: NDArray[np.float32], step: int = 3) -> float:
    """Median of frame minus sky on the window's outer ring (its two outermost rows
    and columns, every ``step``-th pixel), DN: a reused sky that no longer fits."""
    ring = np.concatenate(
        [
            (gray[:2, ::step] - surface[:2, ::step]).ravel(),
            (gray[-2:, ::step] - surface[-2:, ::step]).ravel(),
            (gray[::step, :2] - surface[::step, :2]).ravel(),
            (gray[::step, -2:] - surface[::step, -2:]).ravel(),
        ]
    )
    return _median(ring)


#: sky tiles that must remain outside an excluded disc for the exclusion to apply
_SKY_TILES_MIN = 12


def fit_sky(
    image: NDArray[np.generic],
    samples: int = 12,
    quadratic_min_tiles: int = 48,
    exclude: tuple[float, float, float] | None = None,
) -> SkyModel:
    """The sky as a smooth surface under ``image`` (gray): the window is cut into square
    tiles of ``samples`` x ``samples`` samples (every k-th pixel, k chosen for about
    8 tiles across the shorter side), each tile's median is a sky sample, and a plane
    (a quadratic from ``quadratic_min_tiles`` tiles on) is fitted to them robustly:
    tiles with a high spread (an edge, a light, the Moon's limb) or a residual beyond
    3 robust sigmas (the Moon, a light) are dropped, three times. Median tiles follow
    a light-pollution gradient; the Moon covering < 50 % of a tile leaves its median
    at the sky. ``exclude`` (u, v, radius px in the image): a disc where the Moon is
    expected (a tracking window's), whose tiles are not sky samples: in a window two
    diameters wide the disc is a fifth of the tiles, and a faint Moon's flat inner
    tiles pass the spread test and lift the quadratic under it (an under-exposed full
    Moon at 2592x1944 then shrank to r = 73 of 81 px, 8.7 px off)."""
    h, w = image.shape[:2]
    k = max(1, round(min(h, w) / (8 * samples)))
    ts = samples
    while ts > 2 and (h // (k * ts) < 2 or w // (k * ts) < 2):
        ts -= 1
    t = k * ts
    ny, nx = max(1, h // t), max(1, w // t)
    oy, ox = (h - ny * t) // 2, (w - nx * t) // 2
    sub = image[oy : oy + ny * t : k, ox : ox + nx * t : k]
    tiles: NDArray[np.float32] = np.asarray(
        sub.reshape(ny, ts, nx, ts).transpose(0, 2, 1, 3).reshape(ny * nx, ts * ts),
        dtype=np.float32,
    )
    med: FloatArray = np.median(tiles, axis=1).astype(np.float64)
    mad: FloatArray = np.median(np.abs(tiles - med[:, None]), axis=1).astype(np.float64)
    cx = (ox + (np.arange(nx) + 0.5) * t - 0.5 - w / 2) / max(1.0, w / 2)
    cy = (oy + (np.arange(ny) + 0.5) * t - 0.5 - h / 2) / max(1.0, h / 2)
    gx, gy = np.meshgrid(cx, cy)
    gx, gy = gx.ravel(), gy.ravel()
    n = ny * nx
    sky_tile = np.ones(n, dtype=bool)
    if exclude is not None:
        eu, ev, er = exclude
        tu = gx * max(1.0, w / 2) + w / 2  # tile centres, px
        tv = gy * max(1.0, h / 2) + h / 2
        sky_tile = np.hypot(tu - eu, tv - ev) > er + 0.75 * t  # no part of the tile inside
        if int(sky_tile.sum()) < _SKY_TILES_MIN:  # a small window: too few left
            sky_tile[:] = True
        n_sky = int(sky_tile.sum())
    else:
        n_sky = n
    if n_sky >= quadratic_min_tiles:
        a = np.column_stack([np.ones(n), gx, gy, gx * gx, gx * gy, gy * gy])
    elif n_sky >= 3:
        a = np.column_stack([np.ones(n), gx, gy])
    else:
        a = np.ones((n, 1))
    ok = sky_tile & (mad <= 2.5 * max(_median(mad[sky_tile]), 0.5))
    if int(ok.sum()) < a.shape[1]:
        ok = sky_tile.copy()
    coef = np.zeros(a.shape[1])
    for _ in range(3):
        coef, *_ = np.linalg.lstsq(a[ok], med[ok], rcond=None)
        res = med - a @ coef
        s = 1.4826 * _median(np.abs(res[ok]))
        s = max(s, 0.5 * 1.4826 * _median(mad[ok]) / ts, 0.25)
        keep = ok & (np.abs(res) < 3.0 * s)
        if int(keep.sum()) < a.shape[1] or bool(np.array_equal(keep, ok)):
            break
        ok = keep
    full = np.zeros(6)
    full[: coef.size] = coef
    out = full if coef.size == 6 else full[:3]
    noise = 1.4826 * _median(mad[ok])
    return SkyModel(out, w, h, noise, n, int(ok.sum()))
