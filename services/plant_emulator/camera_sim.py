"""The batch camera: a sampled (frame rate), delayed (latency), quantised measurement.

Pixel positions come from :mod:`skyhold.camera_model` (the shared pinhole model); the
centroid is rounded to whole pixels of the chosen (reduced) resolution, like a colour
blob centroid at the paper's reduced resolution, plus optional Gaussian noise. A control
profile's camera (:class:`~skyhold.schemas.profiles.CameraSpec`, ``profiles.toml``)
replaces the preset's ``cam_*`` fields (:func:`with_camera`); ``None`` keeps them.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from skyhold.camera_model import CameraModel
from skyhold.plant_emulator.plant_params import PlantParams
from skyhold.schemas.profiles import CameraSpec


def with_camera(p: PlantParams, camera: CameraSpec | None) -> PlantParams:
    """The plant with a profile's camera in place of the preset's (``None``: unchanged)."""
    if camera is None:
        return p
    return replace(
        p,
        cam_mode=camera.mode,
        cam_downscale=camera.downscale,
        cam_focal_mm=camera.focal_length_mm,
        cam_fps=camera.frame_rate_hz,
        cam_latency_s=camera.latency_s,
        cam_noise_px=camera.centroid_noise_px,
        cam_quantise=camera.quantise,
    )


def camera_for(p: PlantParams, camera: CameraSpec | None = None) -> CameraModel:
    """The camera model of a preset (sensor mode, then the GPU downscale), or of a
    profile's ``camera`` when given."""
    p = with_camera(p, camera)
    cam = CameraModel.for_mode(p.cam_mode, focal_length_m=p.cam_focal_mm * 1e-3)
    k = max(1, p.cam_downscale)
    return replace(
        cam,
        width=cam.width // k,
        height=cam.height // k,
        pixel_pitch_m=cam.pixel_pitch_m * k,
        frame_rate_hz=p.cam_fps,
    )


class BatchCamera:
    """Observe a direction in platform axes -> (u, v) px, or None if out of view.

    ``camera``: a profile's camera replacing the preset's (None: the preset's)."""

    def __init__(self, p: PlantParams, seed: int = 0, camera: CameraSpec | None = None) -> None:
        p = with_camera(p, camera)
        self.model = camera_for(p)
        self.period_s = 1.0 / p.cam_fps
        self.latency_s = p.cam_latency_s
        self.noise_px = p.cam_noise_px
        self.quantise = p.cam_quantise
        self.rng = np.random.default_rng(seed + 7919)

    def observe(self, d_p: tuple[float, float, float]) -> tuple[float, float] | None:
        """Measured centroid (px) of a target in direction ``d_p`` (platform axes)."""
        px = self.model.direction_to_pixel(d_p)
        if px is None:
            return None
        u, v = px
        if self.noise_px > 0:
            u += float(self.rng.normal(0, self.noise_px))
            v += float(self.rng.normal(0, self.noise_px))
        if self.quantise:
            u, v = float(round(u)), float(round(v))
        if not (0 <= u <= self.model.width - 1 and 0 <= v <= self.model.height - 1):
            return None
        return u, v
