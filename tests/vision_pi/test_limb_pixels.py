"""The session-14 trace estimator (tests/vision_pi/limb_pixels.py) on a noise-free
frame of the independent renderer whose law it can represent: it recovers the centre."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from tests.vision_pi.limb_pixels import fit_limb_pixels
from tests.vision_pi.render import Scene, moon_signal, sky_signal


def _noise_free(sc: Scene) -> np.ndarray:
    sig = sky_signal(sc).astype(np.float64)
    x0, y0, p = moon_signal(sc)
    sig[y0 : y0 + p.shape[0], x0 : x0 + p.shape[1]] += p
    return np.asarray(np.clip(sig * sc.exposure, 0.0, sc.full_scale))


def test_lunar_lambert_half_moon_recovered() -> None:
    # a blurred lunar-Lambert half Moon without maria (r = 20.2 px, 2.6 px blur),
    # started 0.36 px, 0.4 px in radius and 0.1 rad in the Sun's direction off
    sc = replace(
        Scene.for_mode("640x480"),
        u=301.3,
        v=222.8,
        phase=math.pi / 2,
        limb_angle=1.1,
        law="lunar_lambert",
        law_k=0.57,
        blur=2.6,
    )
    img = _noise_free(sc)
    start = (sc.u + 0.3, sc.v - 0.2, sc.radius + 0.4)
    for law in ("ll", "ll_knot"):
        fit = fit_limb_pixels(img, start, sc.limb_angle + 0.1, sc.phase + 0.1, 2.0, law=law)
        assert fit is not None
        assert math.hypot(fit.u - sc.u, fit.v - sc.v) < 0.15, law
        assert abs(fit.radius - sc.radius) < 0.2, law
