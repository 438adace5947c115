"""Control profiles (``profiles.toml``): named sets of firmware parameters and a camera.

One definition for every command that runs a profile (``skyhold sim``, ``skyhold
emulator serve``, ``skyhold demo``)::

    prof = load_profile("skyhold")          # ControlProfile(name, description, params, camera)
    prof.params                             # name -> value, applied over params.toml defaults
    prof.camera                             # CameraSpec, or None: the plant preset's camera
    elements(load_profile("paper"), prof)   # what differs, grouped yaw/pitch (leave-one-out)

Every parameter a profile names is checked against ``params.toml`` when the file is read:
an unknown name, a read-only parameter or a value outside the bounds is a
:class:`ProfileError` whose one-line message names the file, the table and the key.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from importlib import resources
from typing import Any

from skyhold.schemas.params import ParamTable, load_params

#: the packaged profiles; ``skyhold`` is the default of every command but ``sim paper``
PROFILES = ("paper", "skyhold")
DEFAULT_PROFILE = "skyhold"
#: the sensor modes a camera table may name (the OV5647's, ``skyhold/camera_model.py``)
SENSOR_MODES = ("2592x1944", "1296x972", "640x480")
#: the keys of a ``source = "profile"`` camera table, with their types
CAMERA_KEYS: dict[str, type] = {
    "mode": str,
    "downscale": int,
    "focal_length_mm": float,
    "frame_rate_hz": float,
    "latency_s": float,
    "centroid_noise_px": float,
    "quantise": bool,
}


class ProfileError(ValueError):
    """A profile file or name that cannot be used; the message is one line."""


@dataclass(frozen=True)
class CameraSpec:
    """The batch camera of a profile (the twin's ``camera_sim``), SI units.

    ``mode``: OV5647 sensor mode (:data:`SENSOR_MODES`); ``downscale``: GPU resize factor
    after the mode (1 = none); ``focal_length_mm``: lens (mm); ``frame_rate_hz``: frames
    per s; ``latency_s``: capture to the target reaching the MCU (s);
    ``centroid_noise_px``: 1-sigma centre noise per frame and axis (px of the frame);
    ``quantise``: round the centre to whole pixels (a blob centroid) or not (sub-pixel).
    """

    mode: str
    downscale: int
    focal_length_mm: float
    frame_rate_hz: float
    latency_s: float
    centroid_noise_px: float
    quantise: bool


@dataclass(frozen=True)
class ControlProfile:
    """A named set of firmware parameters (over the ``params.toml`` defaults) and the
    batch camera it runs with (``camera`` None: the plant preset's own camera)."""

    name: str
    description: str
    params: dict[str, float] = field(default_factory=dict)
    camera: CameraSpec | None = None
    #: ``[NAME.elements]``: element name -> the parameters that only make sense together
    #: (e.g. gyro aiding and the tracking gains designed for it); see :func:`elements`
    groups: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def firmware_params(self, table: ParamTable | None = None) -> dict[str, float]:
        """Every settable parameter's value under this profile: the defaults with the
        profile's values applied (name -> value in the parameter's unit)."""
        t = table if table is not None else load_params()
        out = {n: s.default for n, s in t.items() if not s.read_only}
        out.update(self.params)
        return out


@dataclass(frozen=True)
class Element:
    """One element of a profile: parameters that differ between two profiles, grouped by
    name (a ``_yaw``/``_pitch`` pair is one element), or the camera (``params`` empty)."""

    name: str
    params: tuple[str, ...]
    #: name -> value in the reference (``paper``) and in the profile (``skyhold``)
    off: dict[str, float]
    on: dict[str, float]

    @property
    def is_camera(self) -> bool:
        return not self.params


_AXIS = re.compile(r"_(yaw|pitch)(?=_|$)")


def element_key(param: str) -> str:
    """The element a parameter belongs to: its name without the axis token
    (``track_yaw_ki`` and ``track_pitch_ki`` -> ``track_ki``)."""
    return _AXIS.sub("", param)


def elements(reference: ControlProfile, profile: ControlProfile) -> list[Element]:
    """What ``profile`` changes from ``reference``: one :class:`Element` per group of
    parameters whose values differ, then ``camera`` if the two cameras differ. A
    parameter in one of ``profile.groups`` (``[NAME.elements]``) belongs to that group;
    any other is grouped by :func:`element_key` (a yaw/pitch pair is one element).
    Elements come in ``params.toml`` order of their first differing parameter. Derived
    from the tables only, so it follows whatever parameters the profiles name."""
    table = load_params()
    off, on = reference.firmware_params(table), profile.firmware_params(table)
    declared = {p: g for g, ps in profile.groups.items() for p in ps}
    groups: dict[str, list[str]] = {}
    for name in table:
        if name in on and on[name] != off[name]:
            groups.setdefault(declared.get(name) or element_key(name), []).append(name)
    for g, ps in profile.groups.items():  # a group moves as a whole, equal members too
        if g in groups:
            groups[g] = [p for p in table if p in ps]
    out = [
        Element(k, tuple(ps), {p: off[p] for p in ps}, {p: on[p] for p in ps})
        for k, ps in groups.items()
    ]
    if reference.camera != profile.camera:
        out.append(Element("camera", (), {}, {}))
    return out


def _params(raw: Any, where: str, table: ParamTable) -> dict[str, float]:
    if not isinstance(raw, dict):
        raise ProfileError(f"{where}: expected a table of parameter = value")
    out: dict[str, float] = {}
    for name, value in raw.items():
        spec = table.get(name)
        if spec is None:
            raise ProfileError(
                f"{where} {name}: unknown firmware parameter (see schemas/params.toml)"
            )
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ProfileError(f"{where} {name}: expected a number, got {value!r}")
        why = spec.check(float(value))
        if why is not None:
            raise ProfileError(f"{where} {name} = {value!r}: {why}")
        out[name] = float(value)
    return out


def _groups(raw: Any, where: str, table: ParamTable) -> dict[str, tuple[str, ...]]:
    if not isinstance(raw, dict):
        raise ProfileError(f"{where}: expected a table of element = [parameter, ...]")
    out: dict[str, tuple[str, ...]] = {}
    seen: dict[str, str] = {}
    for group, names in raw.items():
        if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
            raise ProfileError(f"{where} {group}: expected a list of parameter names")
        for n in names:
            if n not in table:
                raise ProfileError(f"{where} {group}: {n}: unknown firmware parameter")
            if n in seen:
                raise ProfileError(f"{where} {group}: {n} is already in {seen[n]}")
            seen[n] = group
        if group == "camera":
            raise ProfileError(f"{where}: 'camera' is the camera's element, not a group name")
        out[group] = tuple(names)
    return out


def _camera(raw: Any, where: str) -> CameraSpec | None:
    if not isinstance(raw, dict):
        raise ProfileError(f'{where}: missing table (source = "preset" or "profile")')
    source = raw.get("source")
    if source == "preset":
        extra = sorted(set(raw) - {"source"})
        if extra:
            raise ProfileError(f'{where}: source = "preset" takes no {", ".join(extra)}')
        return None
    if source != "profile":
        raise ProfileError(f'{where} source: expected "preset" or "profile", got {source!r}')
    unknown = sorted(set(raw) - set(CAMERA_KEYS) - {"source"})
    if unknown:
        raise ProfileError(f"{where}: unknown key(s) {', '.join(unknown)}")
    vals: dict[str, Any] = {}
    for key, kind in CAMERA_KEYS.items():
        if key not in raw:
            raise ProfileError(f"{where} {key}: missing key")
        v = raw[key]
        if kind is float:
            ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            v = float(v) if ok else v
        else:
            ok = isinstance(v, kind) and (kind is bool or not isinstance(v, bool))
        if not ok:
            raise ProfileError(f"{where} {key}: expected {kind.__name__}, got {v!r}")
        vals[key] = v
    spec = CameraSpec(**vals)
    if spec.mode not in SENSOR_MODES:
        raise ProfileError(f"{where} mode: {spec.mode!r}, choose one of {', '.join(SENSOR_MODES)}")
    if spec.downscale < 1:
        raise ProfileError(f"{where} downscale: must be >= 1, got {spec.downscale}")
    for key in ("focal_length_mm", "frame_rate_hz"):
        if not getattr(spec, key) > 0:
            raise ProfileError(f"{where} {key}: must be > 0, got {getattr(spec, key)!r}")
    for key in ("latency_s", "centroid_noise_px"):
        if not getattr(spec, key) >= 0:
            raise ProfileError(f"{where} {key}: must be >= 0, got {getattr(spec, key)!r}")
    return spec


def parse_profiles(
    text: str,
    source: str = "profiles.toml",
    required: Sequence[str] = PROFILES,
    table: ParamTable | None = None,
) -> dict[str, ControlProfile]:
    """Parse a profiles file: one ``[NAME]`` table per profile with ``description``,
    ``[NAME.params]`` (may be empty), ``[NAME.camera]`` and optionally
    ``[NAME.elements]`` (element = [parameter, ...]: parameters that are switched together
    in a leave-one-out, :func:`elements`). ``required``: profile names that must be
    present. :class:`ProfileError` (one line) on any problem."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{source}: not valid TOML: {exc}") from None
    t = table if table is not None else load_params()
    for name in required:
        if name not in data:
            raise ProfileError(f"{source}: missing table [{name}]")
    out: dict[str, ControlProfile] = {}
    for name, body in data.items():
        if not isinstance(body, dict):
            raise ProfileError(f"{source}: {name}: expected a table [{name}]")
        desc = body.get("description")
        if not isinstance(desc, str) or not desc:
            raise ProfileError(f"{source}: [{name}] description: missing or not a string")
        if "params" not in body:
            raise ProfileError(f"{source}: missing table [{name}.params]")
        unknown = sorted(set(body) - {"description", "params", "camera", "elements"})
        if unknown:
            raise ProfileError(f"{source}: [{name}]: unknown key(s) {', '.join(unknown)}")
        params = _params(body["params"], f"{source}: [{name}.params]", t)
        camera = _camera(body.get("camera"), f"{source}: [{name}.camera]")
        groups = _groups(body.get("elements", {}), f"{source}: [{name}.elements]", t)
        out[name] = ControlProfile(name, desc, params, camera, groups)
    return out


@cache
def load_profiles() -> Mapping[str, ControlProfile]:
    """The packaged profiles (``schemas/profiles.toml``), read and checked once."""
    text = resources.files("skyhold.schemas").joinpath("profiles.toml").read_text("utf-8")
    return parse_profiles(text, "schemas/profiles.toml")


def load_profile(name: str) -> ControlProfile:
    """A packaged profile by name; :class:`ProfileError` for an unknown one."""
    profiles = load_profiles()
    if name not in profiles:
        raise ProfileError(f"unknown profile {name!r}; choose one of {', '.join(profiles)}")
    return profiles[name]
