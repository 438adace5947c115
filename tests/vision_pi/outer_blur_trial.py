"""A trial, not wired into the detector (session 21, issue 14): a partial Moon's PSF blur
by direction measured on the outer half of each lit-limb ray's fall, given to the phase
correction as its elliptical PSF (docs/vision.md, "Session 21", estimator 4).

Why the outer half: beyond the step + ramp edge the profile is the PSF's spread of the
rim, and hardly the shading law's, which the search-based measure
(:func:`~skyhold.vision_pi.edge_blur.fit_directional_blur`) confuses with a PSF on
partial Moons. Per lit-limb point: the second moment of the fall from the edge to
``OUTER_SIGMAS`` x the edge sigma beyond it (px^2, 0.25 px samples, unclipped, above a
local sky line fitted beyond that window); the frame's less the round model's on the
same rays, divided by the model's own response to a blur ``GAIN_FACTOR`` x wider (the
window truncates: ~0.5); then
sigma^2(phi) = a + b cos 2 phi + c sin 2 phi by Tukey-reweighted least squares, kept
where hypot(b, c) is at least ``MIN_Z`` standard errors. Gates: not on clipped limbs
(the model here is not clipped), not below ``low_snr`` (the step alone), not past
``MAX_PHASE_DEG`` (crescents, measured worse).

:func:`trial` patches :func:`skyhold.vision_pi.detector._phase_corrected_circle` for its
``with`` block; ``python -m tests.vision_pi.outer_blur_trial CASE MODE PHASE [N]`` prints
the independent renderer's frames with and without it.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi import detector
from skyhold.vision_pi import phase_correction as pc_module
from skyhold.vision_pi.circle_fit import position_angles
from skyhold.vision_pi.edge_blur import DirectionalBlur
from skyhold.vision_pi.edge_points import ray_profiles
from skyhold.vision_pi.phase_bias import lit_disc_patch
from skyhold.vision_pi.smear_estimate import EdgeEstimate
from skyhold.vision_pi.step_ramp import psf_sigma

FloatArray = NDArray[np.float64]
OUTER_SIGMAS = 2.5
SKY_SIGMAS = 3.0
GAIN_FACTOR = 1.2
MIN_Z = 4.0
MAX_PHASE_DEG = 100.0
#: the edge sigma (px) below which the trial does not measure (0: no such gate)
MIN_SIGMA_PX = 0.0
_TUKEY_C = 4.685


def outer_variance(
    image: NDArray[np.float32], points: FloatArray, centre: tuple[float, float], sigma: float
) -> FloatArray:
    """Per edge point (N, 2 px), the second moment (px^2) about it of the profile's fall
    from the point to ``OUTER_SIGMAS`` x ``sigma`` px outward along its ray from
    ``centre``, above the local sky: a line through the ray's samples from 1 px beyond
    that window to ``SKY_SIGMAS`` x ``sigma`` + 2 px further (a street light's halo or a
    cloud's glow beside the limb slopes the sky under the fall in one direction, which
    the frame's sky model does not take out and the moment would read as blur)."""
    d = points - np.asarray(centre)
    unit = d / np.hypot(d[:, 0], d[:, 1])[:, None]
    step = 0.25
    window = OUTER_SIGMAS * sigma
    offsets = np.arange(-1.0, window + SKY_SIGMAS * sigma + 2.0 + step / 2, step)
    prof = ray_profiles(image, points, unit, offsets).astype(np.float64)
    beyond = offsets > window + 1.0
    line = np.stack([np.ones(int(beyond.sum())), offsets[beyond]], 1)
    sky = np.linalg.lstsq(line, prof[:, beyond].T, rcond=None)[0]  # (2, N)
    prof -= sky[0][:, None] + sky[1][:, None] * offsets[None, :]
    fall = prof[:, :-1] - prof[:, 1:]
    x = offsets[:-1] + step / 2
    w = fall * ((x >= 0) & (x <= window))[None, :]
    return np.asarray((w * x * x).sum(1) / np.maximum(w.sum(1), 1e-9))


def harmonic(phi: FloatArray, y: FloatArray) -> tuple[FloatArray, float]:
    """(a, b, c) of y = a + b cos 2 phi + c sin 2 phi by Tukey-reweighted least squares,
    and the standard error of b and c (their rms) from the weighted residuals, inflated
    by the kept residuals' lag-1 correlation along the limb (neighbouring rays share
    pixels, and a smooth misfit the harmonic does not take is no independent noise):
    sqrt((1 + rho) / (1 - rho)), as :func:`~skyhold.vision_pi.circle_fit.correlation_inflation`."""
    design = np.stack([np.ones_like(phi), np.cos(2 * phi), np.sin(2 * phi)], 1)
    w = np.ones_like(y)
    coef = np.linalg.lstsq(design, y, rcond=None)[0]
    for _ in range(10):
        res = y - design @ coef
        scale = max(1.4826 * float(np.median(np.abs(res))), 1e-6)
        u = res / (_TUKEY_C * scale)
        w = np.where(np.abs(u) < 1, (1 - u * u) ** 2, 0.0)
        sw = np.sqrt(w)
        coef = np.linalg.lstsq(design * sw[:, None], y * sw, rcond=None)[0]
    res = y - design @ coef
    s2 = float(np.sum(w * res**2) / max(1.0, float(np.sum(w)) - 3.0))
    cov = s2 * np.linalg.inv((design * w[:, None]).T @ design)
    kept = (w > 0)[np.argsort(phi)]
    seq = res[np.argsort(phi)][kept]
    seq = seq - seq.mean()
    den = float(seq @ seq)
    rho = min(0.99, max(0.0, float(seq[1:] @ seq[:-1]) / den)) if den > 0 else 0.0
    inflation = min(math.sqrt(seq.size), math.sqrt((1.0 + rho) / (1.0 - rho)))
    return np.asarray(coef), inflation * math.sqrt(0.5 * (cov[1, 1] + cov[2, 2]))


def outer_blur(
    signal: NDArray[np.float32],
    rays: FloatArray,
    circle: tuple[float, float, float],
    theta: float,
    phase: float,
    est: EdgeEstimate,
    half_arc: float,
) -> tuple[DirectionalBlur | None, float]:
    """The blur by direction (edge sigma^2, px^2, its rms the estimator's) and its
    anisotropy's significance z, or (None, z) where z < ``MIN_Z`` or unmeasurable."""
    cu, cv, _ = circle
    data = est.on(signal, rays, (cu, cv))
    pts = data.points[np.abs(position_angles(data.points, (cu, cv), theta)) < half_arc]
    if pts.shape[0] < 16:
        return None, math.nan
    s0 = est.sigmas[0]
    shape = (int(signal.shape[0]), int(signal.shape[1]))
    vd = outer_variance(signal, pts, (cu, cv), s0)
    ang = np.arctan2(pts[:, 1] - cv, pts[:, 0] - cu)
    model_var = []
    model_pts: FloatArray | None = None
    for factor in (1.0, GAIN_FACTOR):
        mx, my, model = lit_disc_patch(shape, circle, theta, phase, psf_sigma(s0 * factor))
        shift = np.array([mx, my], dtype=np.float64)
        if model_pts is None:  # the model's edge on the ray nearest each data point's
            ref = est.on(model, rays - shift, (cu - mx, cv - my)).points + shift
            ang_m = np.arctan2(ref[:, 1] - cv, ref[:, 0] - cu)
            near = np.argmin(np.abs(np.angle(np.exp(1j * (ang[:, None] - ang_m[None, :])))), 1)
            model_pts = ref[near]
        model_var.append(outer_variance(model, model_pts - shift, (cu - mx, cv - my), s0))
    gain = float(np.median((model_var[1] - model_var[0]) / ((GAIN_FACTOR**2 - 1) * s0 * s0)))
    if not gain > 0.05:
        return None, math.nan
    dv = (vd - model_var[0]) / gain
    ok = np.isfinite(dv)
    coef, se = harmonic(ang[ok], dv[ok])
    z = math.hypot(coef[1], coef[2]) / max(se, 1e-12)
    a = s0 * s0 + coef[0]
    if z < MIN_Z or not a > 0:
        return None, z
    k = s0 * s0 / a  # the shape only: the rms blur stays the estimator's
    out = DirectionalBlur(s0 * s0, float(coef[1]) * k, float(coef[2]) * k)
    if out.min_sigma**2 <= 1.0 / 12.0 + 0.01:
        return None, z
    return out, z


#: each call's (z, blur or None) while :func:`trial` is on
LOG: list[tuple[float, DirectionalBlur | None]] = []


@contextmanager
def trial() -> Iterator[None]:
    """The detector's phase correction with :func:`outer_blur`'s elliptical PSF where
    it is measured (within the gates of the module's docstring)."""
    names, sub = vars(detector), vars(pc_module)  # the modules' globals the calls look up
    original = names["_phase_corrected_circle"]

    def patched(
        signal: NDArray[np.float32],
        rays: FloatArray,
        circle: tuple[float, float, float],
        theta: float,
        phase: float,
        est: EdgeEstimate,
        half_arc: float,
        *args: Any,
        **kw: Any,
    ) -> Any:
        if (
            est.directional is None
            and kw.get("smear") is None
            and kw.get("clipped") is None
            and est.full_model
            and phase <= math.radians(MAX_PHASE_DEG)
            and est.sigmas[0] >= MIN_SIGMA_PX
        ):
            blur, z = outer_blur(signal, rays, circle, theta, phase, est, half_arc)
            LOG.append((z, blur))
            if blur is not None:
                saved = sub["_psf_anisotropy"]
                sub["_psf_anisotropy"] = lambda *a, **k: blur  # shape-free already
                try:
                    return original(
                        signal, rays, circle, theta, phase,
                        replace(est, edges=None, centre=None, directional=blur),
                        half_arc, *args, **kw,
                    )  # fmt: skip
                finally:
                    sub["_psf_anisotropy"] = saved
        return original(signal, rays, circle, theta, phase, est, half_arc, *args, **kw)

    names["_phase_corrected_circle"] = patched
    try:
        yield
    finally:
        names["_phase_corrected_circle"] = original


def main(argv: list[str]) -> int:
    """Print one independent-renderer case's frames without and with the trial."""
    from .indep import PHASES, run_case

    if len(argv) < 3:
        print(__doc__.splitlines()[0], file=sys.stderr)
        print("usage: outer_blur_trial CASE MODE PHASE [FRAMES]", file=sys.stderr)
        return 2
    case, mode, phase = argv[:3]
    n = int(argv[3]) if len(argv) > 3 else 6
    if phase not in PHASES:
        print(f"outer_blur_trial: phase must be one of {', '.join(PHASES)}", file=sys.stderr)
        return 2
    base = run_case(mode, phase, case, n)
    with trial():
        on = run_case(mode, phase, case, n)
    print("without", " ".join(f"{r.err:.3f}" for r in base))
    print("with   ", " ".join(f"{r.err:.3f}" for r in on))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
