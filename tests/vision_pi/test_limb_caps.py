"""The session-18 joint limb + caps fit (tests/vision_pi/limb_caps.py) on noise-free
frames of the independent renderer: with a mare at the limb inside the blur zone it
recovers the centre that the same fit without the cap misses, and the image-derived
start finds the mare."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from tests.vision_pi.limb_caps import Cap, caps_from_image, fit_limb_caps
from tests.vision_pi.render import Mare, Scene, moon_signal, sky_signal


def _noise_free(sc: Scene) -> np.ndarray:
    sig = sky_signal(sc).astype(np.float64)
    x0, y0, p = moon_signal(sc)
    sig[y0 : y0 + p.shape[0], x0 : x0 + p.shape[1]] += p
    return np.asarray(np.clip(sig * sc.exposure, 0.0, sc.full_scale))


def _scene() -> Scene:
    # a blurred (2.5 px) lunar-Lambert full Moon, r = 20.2 px, with one mare reaching
    # the limb on the +u side and one in the middle of the disc
    z = 0.35
    limb = Mare((math.sqrt(1.0 - z * z), 0.0, z), radius=0.45, albedo=0.5)
    mid = Mare((-0.2, -0.1, math.sqrt(1.0 - 0.05)), radius=0.3, albedo=0.55)
    return replace(
        Scene.for_mode("640x480"),
        u=301.3,
        v=222.8,
        law="lunar_lambert",
        law_k=0.6,
        blur=2.5,
        maria=(limb, mid),
    )


def test_cap_at_the_limb_fitted_jointly_recovers_the_centre() -> None:
    sc = _scene()
    img = _noise_free(sc)
    start = (sc.u + 0.3, sc.v - 0.2, sc.radius + 0.3)
    m = sc.maria[0]
    c = np.array(m.centre) + np.array([-0.05, 0.04, 0.0])
    cap = Cap(tuple(float(q) for q in c / np.linalg.norm(c)), m.radius - 0.03, 0.6)  # type: ignore[arg-type]
    fit = fit_limb_caps(img, start, 2.0, [cap], "lunar_lambert", 0.7, law_free=True)
    assert fit is not None and len(fit.caps) == 1
    assert math.hypot(fit.u - sc.u, fit.v - sc.v) < 0.03
    assert abs(fit.caps[0].albedo - m.albedo) < 0.05
    # the same fit with no cap takes the mare for the limb
    bare = fit_limb_caps(img, start, 2.0, [], "lunar_lambert", 0.7, law_free=True)
    assert bare is not None
    assert math.hypot(bare.u - sc.u, bare.v - sc.v) > 0.1


def test_caps_from_image_start_the_joint_fit() -> None:
    # the mid-disc mare found where it is; of the limb mare only its inner part is out
    # of the blur zone, found on its side of the disc; the joint fit from those caps
    # (law parameter free, started at the image's) recovers the centre
    sc = _scene()
    img = _noise_free(sc)
    caps, k = caps_from_image(img, (sc.u, sc.v, sc.radius), sc.blur, "lunar_lambert")
    assert abs(k - sc.law_k) <= 0.1
    mid, limb = sc.maria[1], sc.maria[0]
    assert min(math.acos(min(1.0, float(np.dot(c.centre, mid.centre)))) for c in caps) < 0.05
    assert any(abs(math.atan2(c.centre[1], c.centre[0])) < 0.2 for c in caps), caps
    start = (sc.u + 0.3, sc.v - 0.2, sc.radius + 0.3)
    fit = fit_limb_caps(img, start, 2.0, caps, "lunar_lambert", k, law_free=True)
    assert fit is not None
    assert math.hypot(fit.u - sc.u, fit.v - sc.v) < 0.05
    assert limb.albedo - 0.05 < min(c.albedo for c in fit.caps) < limb.albedo + 0.05
