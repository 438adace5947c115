"""Pinhole camera model shared by the vision service and the emulator: pixels <-> angles.

Frames and conventions
----------------------
* The camera looks along the platform's +x_p axis (the line of sight, LOS).
* Image axes: ``u`` to the right, ``v`` down, the centre of the top-left pixel is (0, 0).
  With +z_p up in the image, "right" is -y_p.
* Angular tracking errors (rad) are the rotations the platform must make to put the
  target on the optical axis: ``yaw`` about +z_p (positive when the target lies towards
  +y_p, i.e. to the left in the image), ``pitch`` about +y_p (positive when the target
  lies towards -z_p, i.e. below the centre).

Defaults: Raspberry Pi Camera v1.3 (OmniVision OV5647, 2592x1944 active pixels of
1.4 um, datasheet) behind a 25 mm M12 telephoto lens. The paper only says "a modified
higher magnification lens"; 25 mm is our stated choice: 56 urad per full-resolution
pixel, an 8.3 deg x 6.2 deg field, and a Moon disc (0.52 deg) about 162 px across.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

#: OV5647 sensor, full resolution (px) and pixel pitch (m), from the OmniVision datasheet.
OV5647_FULL = (2592, 1944)
OV5647_PIXEL_PITCH_M = 1.4e-6
#: Our stated lens choice (m).
DEFAULT_FOCAL_LENGTH_M = 25e-3
#: Mean apparent angular diameter of the Moon (rad): 0.518 deg.
MOON_ANGULAR_DIAMETER_RAD = math.radians(0.518)

#: OV5647 sensor modes as (width, height, binning factor). 640x480 is the 4x4-binned,
#: slightly cropped VGA mode; 1296x972 the 2x2-binned mode.
SENSOR_MODES: dict[str, tuple[int, int, int]] = {
    "2592x1944": (2592, 1944, 1),
    "1296x972": (1296, 972, 2),
    "640x480": (640, 480, 4),
}


@dataclass(frozen=True)
class CameraModel:
    """A distortion-free pinhole camera.

    Attributes:
        width, height: image size (px).
        pixel_pitch_m: effective pixel pitch including binning (m).
        focal_length_m: lens focal length (m).
        exposure_s: exposure time (s).
        frame_rate_hz: frame rate (Hz).
    """

    width: int = OV5647_FULL[0]
    height: int = OV5647_FULL[1]
    pixel_pitch_m: float = OV5647_PIXEL_PITCH_M
    focal_length_m: float = DEFAULT_FOCAL_LENGTH_M
    exposure_s: float = 2e-3
    frame_rate_hz: float = 30.0

    @classmethod
    def for_mode(cls, mode: str, **overrides: float) -> CameraModel:
        """The OV5647 model in one of :data:`SENSOR_MODES` (e.g. ``"640x480"``)."""
        try:
            width, height, binning = SENSOR_MODES[mode]
        except KeyError:
            raise ValueError(
                f"unknown sensor mode {mode!r}; choose one of {', '.join(SENSOR_MODES)}"
            ) from None
        model = cls(width=width, height=height, pixel_pitch_m=OV5647_PIXEL_PITCH_M * binning)
        return replace(model, **overrides)  # type: ignore[arg-type]

    @property
    def focal_px(self) -> float:
        """Focal length in pixels (px)."""
        return self.focal_length_m / self.pixel_pitch_m

    @property
    def cx(self) -> float:
        """Principal point, u (px)."""
        return (self.width - 1) / 2.0

    @property
    def cy(self) -> float:
        """Principal point, v (px)."""
        return (self.height - 1) / 2.0

    @property
    def rad_per_px(self) -> float:
        """Angular size of one pixel at the centre (rad)."""
        return 1.0 / self.focal_px

    @property
    def moon_radius_px(self) -> float:
        """Apparent radius of the Moon (px)."""
        return self.focal_px * math.tan(MOON_ANGULAR_DIAMETER_RAD / 2.0)

    def direction_to_pixel(self, d_p: tuple[float, float, float]) -> tuple[float, float] | None:
        """Project a direction in platform axes (any length) to (u, v) px; None if behind."""
        dx, dy, dz = d_p
        if dx <= 0.0:
            return None
        f = self.focal_px
        return self.cx - f * dy / dx, self.cy - f * dz / dx

    def pixel_to_direction(self, u: float, v: float) -> tuple[float, float, float]:
        """Unit direction in platform axes of pixel (u, v)."""
        f = self.focal_px
        dx, dy, dz = 1.0, -(u - self.cx) / f, -(v - self.cy) / f
        n = math.sqrt(dx * dx + dy * dy + dz * dz)
        return dx / n, dy / n, dz / n

    def pixel_to_errors(self, u: float, v: float) -> tuple[float, float]:
        """Tracking errors (yaw, pitch) in rad for a target seen at (u, v) px."""
        dx, dy, dz = self.pixel_to_direction(u, v)
        return math.atan2(dy, dx), math.atan2(-dz, math.hypot(dx, dy))

    def errors_to_pixel(self, yaw: float, pitch: float) -> tuple[float, float]:
        """Inverse of :meth:`pixel_to_errors`: where a target at (yaw, pitch) rad appears."""
        d = (math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), -math.sin(pitch))
        px = self.direction_to_pixel(d)
        if px is None:
            raise ValueError("direction is behind the camera")
        return px
