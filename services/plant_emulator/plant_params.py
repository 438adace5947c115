"""Plant presets (``presets/*.toml``) as a flat, typed parameter record (SI units)."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, fields, replace
from importlib import resources
from typing import Any

import numpy as np
from numpy.typing import NDArray

PRESETS = ("modeller", "etx90")


@dataclass(frozen=True)
class PlantParams:
    """Everything the plant, sensors and batch camera need. See ``presets/modeller.toml``."""

    name: str
    inertia_p: tuple[tuple[float, float, float], ...]  # platform tensor, kg m^2
    inertia_g: tuple[float, float, float]  # gimbal principal inertias, kg m^2
    mass_p: float
    mass_g: float
    motor_r: float  # ohm
    motor_kt: float  # N m / A
    motor_ke: float  # V s / rad
    motor_j: float  # rotor inertia, kg m^2
    motor_l: float  # H (0 -> quasi-static current)
    supply_v: float
    pwm_hz: float
    pwm_counts: int  # 0 -> continuous duty
    dead_time_s: float
    fric_c: tuple[float, float]  # Coulomb (yaw, pitch), N m
    fric_s: tuple[float, float]  # static / break-away, N m
    fric_v: tuple[float, float]  # viscous, N m s / rad
    cable_k: tuple[float, float]  # N m / rad
    cable_c: tuple[float, float]  # N m s / rad
    latency_s: float  # sampling -> PWM update, s
    gyro_lsb_per_dps: float
    gyro_fs_dps: float
    gyro_noise: float  # deg/s/sqrt(Hz)
    gyro_bias0: float  # deg/s (bound of the drawn initial bias)
    gyro_walk: float  # deg/s/sqrt(s)
    gyro_cross: float  # fraction
    gyro_dlpf_hz: float
    gyro_delay_s: float
    gyro_quantise: bool
    pot_travel_deg: float
    pot_bits: int
    pot_noise_lsb: float
    cam_mode: str
    cam_downscale: int
    cam_focal_mm: float
    cam_fps: float
    cam_latency_s: float
    cam_noise_px: float
    cam_quantise: bool
    #: first mass moment (m c_x, m c_y) of the yawing assembly (gimbal + platform) about
    #: the yaw axis, gimbal axes, kg m (0 = balanced)
    imbalance_yaw: tuple[float, float] = (0.0, 0.0)
    #: position of the yaw axis (at the base) from the rotation centre of the base motion,
    #: base axes, m: a hand-held test pivots about the wrist, not the yaw axis (0 = on it)
    base_pivot_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def with_(self, **changes: Any) -> PlantParams:
        """A copy with some fields changed."""
        return replace(self, **changes)

    @property
    def inertia_p_matrix(self) -> NDArray[np.float64]:
        """Platform inertia tensor (3x3, kg m^2)."""
        return np.asarray(self.inertia_p, dtype=np.float64)


def field_names() -> list[str]:
    """Names of all plant parameters."""
    return [f.name for f in fields(PlantParams)]


def _pair(d: dict[str, Any], key: str) -> tuple[float, float]:
    return float(d["yaw"][key]), float(d["pitch"][key])


def _triple(xs: list[Any]) -> tuple[float, float, float]:
    if len(xs) != 3:
        raise ValueError(f"expected 3 values, got {xs!r}")
    return float(xs[0]), float(xs[1]), float(xs[2])


def parse_preset(text: str) -> PlantParams:
    """Parse a preset TOML text."""
    d = tomllib.loads(text)
    m, h, g, pot, cam = d["motor"], d["hbridge"], d["gyro"], d["pot"], d["camera"]
    fr, cb = d["friction"], d["cable"]
    return PlantParams(
        name=str(d["name"]),
        inertia_p=tuple(_triple(row) for row in d["platform"]["inertia"]),
        inertia_g=_triple(d["gimbal"]["inertia_diag"]),
        mass_p=float(d["platform"]["mass_kg"]),
        mass_g=float(d["gimbal"]["mass_kg"]),
        motor_r=float(m["resistance_ohm"]),
        motor_kt=float(m["torque_constant_nm_per_a"]),
        motor_ke=float(m["backemf_v_s_per_rad"]),
        motor_j=float(m["rotor_inertia_kg_m2"]),
        motor_l=float(m["inductance_h"]),
        supply_v=float(h["supply_v"]),
        pwm_hz=float(h["pwm_hz"]),
        pwm_counts=int(h["pwm_counts"]),
        dead_time_s=float(h["dead_time_s"]),
        fric_c=_pair(fr, "coulomb_nm"),
        fric_s=_pair(fr, "static_nm"),
        fric_v=_pair(fr, "viscous_nm_s"),
        cable_k=_pair(cb, "stiffness_nm_per_rad"),
        cable_c=_pair(cb, "damping_nm_s_per_rad"),
        latency_s=float(d["mcu"]["latency_s"]),
        gyro_lsb_per_dps=float(g["lsb_per_dps"]),
        gyro_fs_dps=float(g["full_scale_dps"]),
        gyro_noise=float(g["noise_density_dps_rthz"]),
        gyro_bias0=float(g["initial_bias_dps"]),
        gyro_walk=float(g["bias_walk_dps_per_rts"]),
        gyro_cross=float(g["cross_axis"]),
        gyro_dlpf_hz=float(g["dlpf_hz"]),
        gyro_delay_s=float(g["dlpf_delay_s"]),
        gyro_quantise=True,
        pot_travel_deg=float(pot["travel_deg"]),
        pot_bits=int(pot["adc_bits"]),
        pot_noise_lsb=float(pot["noise_lsb"]),
        cam_mode=str(cam["mode"]),
        cam_downscale=int(cam["downscale"]),
        cam_focal_mm=float(cam["focal_length_mm"]),
        cam_fps=float(cam["frame_rate_hz"]),
        cam_latency_s=float(cam["latency_s"]),
        cam_noise_px=float(cam["centroid_noise_px"]),
        cam_quantise=True,
        imbalance_yaw=_pair2(d.get("imbalance", {}), "yaw_first_moment_kg_m"),
        base_pivot_m=_triple(d.get("imbalance", {}).get("base_pivot_m", [0.0, 0.0, 0.0])),
    )


def _pair2(d: dict[str, Any], key: str) -> tuple[float, float]:
    xs = d.get(key, [0.0, 0.0])
    if len(xs) != 2:
        raise ValueError(f"{key}: expected 2 values, got {xs!r}")
    return float(xs[0]), float(xs[1])


def load_preset(name: str = "modeller") -> PlantParams:
    """A packaged preset by name (``modeller`` or ``etx90``)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    pkg = resources.files("skyhold.plant_emulator").joinpath("presets", f"{name}.toml")
    return parse_preset(pkg.read_text("utf-8"))
