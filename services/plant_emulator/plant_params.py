"""Plant presets (``presets/*.toml``) as a flat, typed parameter record (SI units)."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

PRESETS = ("modeller", "etx90")
#: --preset help shared by every command that takes a plant
PRESET_HELP = (
    "plant: a packaged preset (modeller, etx90) or your own plant file, a .toml laid out "
    "like the preset (start from `skyhold emulator preset modeller > my-rig.toml`) "
    "(default: %(default)s)"
)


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


class PresetError(ValueError):
    """A plant file that cannot be used; the message names the file, table and key."""


_POSITIVE = "> 0"
_NONNEG = ">= 0"


class _Reader:
    """Typed, range-checked access to a parsed preset, with errors naming the key."""

    def __init__(self, data: dict[str, Any], source: str) -> None:
        self.data, self.source = data, source

    def fail(self, where: str, msg: str) -> PresetError:
        return PresetError(f"{self.source}: {where}: {msg}")

    def _raw(self, table: str, key: str) -> Any:
        node: Any = self.data
        parts = table.split(".") if table else []
        for i, part in enumerate(parts):
            if not isinstance(node, dict) or part not in node:
                return self._missing("[" + ".".join(parts[: i + 1]) + "]", "table")
            node = node[part]
        if not isinstance(node, dict) or key not in node:
            return self._missing(self._where(table, key), "key")
        return node[key]

    def _missing(self, where: str, what: str) -> Any:
        raise self.fail(where, f"missing {what} (see presets/modeller.toml for the layout)")

    @staticmethod
    def _where(table: str, key: str) -> str:
        return f"[{table}] {key}" if table else key

    def num(
        self, table: str, key: str, check: str | None = None, default: float | None = None
    ) -> float:
        """A finite number (int or float in the file); ``check`` is ``> 0`` or ``>= 0``."""
        if default is not None and not self._has(table, key):
            return default
        v = self._raw(table, key)
        return self._check_num(v, self._where(table, key), check)

    def _check_num(self, v: Any, where: str, check: str | None) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(where, f"expected a number, got {v!r}")
        x = float(v)
        if x != x or x in (float("inf"), float("-inf")):
            raise self.fail(where, f"must be finite, got {v!r}")
        if check == _POSITIVE and not x > 0:
            raise self.fail(where, f"must be > 0, got {v!r}")
        if check == _NONNEG and not x >= 0:
            raise self.fail(where, f"must be >= 0, got {v!r}")
        return x

    def integer(self, table: str, key: str) -> int:
        v = self._raw(table, key)
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise self.fail(self._where(table, key), f"expected an integer >= 0, got {v!r}")
        return int(v)

    def text(self, table: str, key: str) -> str:
        v = self._raw(table, key)
        if not isinstance(v, str) or not v:
            raise self.fail(self._where(table, key), f"expected a non-empty string, got {v!r}")
        return v

    def vector(
        self,
        table: str,
        key: str,
        n: int,
        check: str | None = None,
        default: tuple[float, ...] | None = None,
    ) -> tuple[float, ...]:
        if default is not None and not self._has(table, key):
            return default
        where = self._where(table, key)
        v = self._raw(table, key)
        if not isinstance(v, list) or len(v) != n:
            raise self.fail(where, f"expected a list of {n} numbers, got {v!r}")
        return tuple(self._check_num(x, where, check) for x in v)

    def pair(self, table: str, key: str, check: str) -> tuple[float, float]:
        """(yaw, pitch) from ``[table.yaw]`` and ``[table.pitch]``."""
        return self.num(f"{table}.yaw", key, check), self.num(f"{table}.pitch", key, check)

    def _has(self, table: str, key: str) -> bool:
        node: Any = self.data
        for part in table.split(".") if table else []:
            if not isinstance(node, dict) or part not in node:
                return False
            node = node[part]
        return isinstance(node, dict) and key in node


def _inertia_tensor(r: _Reader) -> tuple[tuple[float, float, float], ...]:
    where = "[platform] inertia"
    rows = r._raw("platform", "inertia")
    if not isinstance(rows, list) or len(rows) != 3:
        raise r.fail(where, f"expected 3 rows of 3 numbers, got {rows!r}")
    t = tuple(
        tuple(r._check_num(x, where, None) for x in row)
        if isinstance(row, list) and len(row) == 3
        else r._missing(where, "row of 3 numbers")
        for row in rows
    )
    m = np.array(t)
    if not np.allclose(m, m.T):
        raise r.fail(where, "must be symmetric")
    if np.min(np.linalg.eigvalsh(m)) <= 0:
        raise r.fail(where, "must be positive definite (an inertia tensor, kg m^2)")
    return t  # type: ignore[return-value]


def parse_preset(text: str, source: str = "preset") -> PlantParams:
    """Parse a preset TOML text; :class:`PresetError` names ``source``, the line (TOML
    syntax) or the table and key (missing, mistyped or out-of-range values)."""
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PresetError(f"{source}: not valid TOML: {exc}") from None
    r = _Reader(d, source)
    pos, nonneg = _POSITIVE, _NONNEG
    p = PlantParams(
        name=r.text("", "name"),
        inertia_p=_inertia_tensor(r),
        inertia_g=r.vector("gimbal", "inertia_diag", 3, pos),  # type: ignore[arg-type]
        mass_p=r.num("platform", "mass_kg", pos),
        mass_g=r.num("gimbal", "mass_kg", pos),
        motor_r=r.num("motor", "resistance_ohm", pos),
        motor_kt=r.num("motor", "torque_constant_nm_per_a", pos),
        motor_ke=r.num("motor", "backemf_v_s_per_rad", nonneg),
        motor_j=r.num("motor", "rotor_inertia_kg_m2", nonneg),
        motor_l=r.num("motor", "inductance_h", nonneg),
        supply_v=r.num("hbridge", "supply_v", pos),
        pwm_hz=r.num("hbridge", "pwm_hz", pos),
        pwm_counts=r.integer("hbridge", "pwm_counts"),
        dead_time_s=r.num("hbridge", "dead_time_s", nonneg),
        fric_c=r.pair("friction", "coulomb_nm", nonneg),
        fric_s=r.pair("friction", "static_nm", nonneg),
        fric_v=r.pair("friction", "viscous_nm_s", nonneg),
        cable_k=r.pair("cable", "stiffness_nm_per_rad", nonneg),
        cable_c=r.pair("cable", "damping_nm_s_per_rad", nonneg),
        latency_s=r.num("mcu", "latency_s", nonneg),
        gyro_lsb_per_dps=r.num("gyro", "lsb_per_dps", pos),
        gyro_fs_dps=r.num("gyro", "full_scale_dps", pos),
        gyro_noise=r.num("gyro", "noise_density_dps_rthz", nonneg),
        gyro_bias0=r.num("gyro", "initial_bias_dps", nonneg),
        gyro_walk=r.num("gyro", "bias_walk_dps_per_rts", nonneg),
        gyro_cross=r.num("gyro", "cross_axis", nonneg),
        gyro_dlpf_hz=r.num("gyro", "dlpf_hz", pos),
        gyro_delay_s=r.num("gyro", "dlpf_delay_s", nonneg),
        gyro_quantise=True,
        pot_travel_deg=r.num("pot", "travel_deg", pos),
        pot_bits=r.integer("pot", "adc_bits"),
        pot_noise_lsb=r.num("pot", "noise_lsb", nonneg),
        cam_mode=r.text("camera", "mode"),
        cam_downscale=max(1, r.integer("camera", "downscale")),
        cam_focal_mm=r.num("camera", "focal_length_mm", pos),
        cam_fps=r.num("camera", "frame_rate_hz", pos),
        cam_latency_s=r.num("camera", "latency_s", nonneg),
        cam_noise_px=r.num("camera", "centroid_noise_px", nonneg),
        cam_quantise=True,
        imbalance_yaw=r.vector("imbalance", "yaw_first_moment_kg_m", 2, None, (0.0, 0.0)),  # type: ignore[arg-type]
        base_pivot_m=r.vector("imbalance", "base_pivot_m", 3, None, (0.0, 0.0, 0.0)),  # type: ignore[arg-type]
    )
    for axis, (c, st) in zip(("yaw", "pitch"), zip(p.fric_c, p.fric_s, strict=True), strict=True):
        if st < c:
            raise r.fail(
                f"[friction.{axis}] static_nm", f"must be >= coulomb_nm ({c:g}), got {st:g}"
            )
    if 2 * p.dead_time_s * p.pwm_hz >= 1.0:
        raise r.fail("[hbridge] dead_time_s", "two dead times must fit in one PWM period")
    return p


def preset_text(name: str) -> str:
    """The TOML text of a packaged preset (with its sources and assumptions)."""
    if name not in PRESETS:
        raise PresetError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    pkg = resources.files("skyhold.plant_emulator").joinpath("presets", f"{name}.toml")
    return pkg.read_text("utf-8")


def load_preset(name: str = "modeller") -> PlantParams:
    """A packaged preset by name (``modeller`` or ``etx90``) or a plant file (a path to a
    ``.toml`` laid out like ``presets/modeller.toml``); :class:`PresetError` otherwise."""
    if name in PRESETS:
        return parse_preset(preset_text(name), f"preset {name}")
    path = Path(name)
    if path.suffix != ".toml" and not path.exists():
        raise PresetError(
            f"unknown preset {name!r}: choose one of {', '.join(PRESETS)} or give a plant "
            "file (.toml, laid out like presets/modeller.toml)"
        )
    try:
        text = path.read_text("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise PresetError(f"cannot read plant file {name}: {exc}") from None
    return parse_preset(text, name)
