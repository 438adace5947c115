"""The batch camera: a sampled (frame rate), delayed (latency), quantised measurement.

Pixel positions come from :mod:`skyhold.camera_model` (the shared pinhole model); the
centroid is rounded to whole pixels of the chosen (reduced) resolution, like a colour
blob centroid at the paper's reduced resolution, plus optional Gaussian noise.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from skyhold.camera_model import CameraModel
from skyhold.plant_emulator.plant_params import PlantParams


def camera_for(p: PlantParams) -> CameraModel:
    """The camera model of a preset (sensor mode, then the GPU downscale)."""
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
    """Observe a direction in platform axes -> (u, v) px, or None if out of view."""

    def __init__(self, p: PlantParams, seed: int = 0) -> None:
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
