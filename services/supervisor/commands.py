"""Command core: CLI words -> a ``skyhold.Command``, and a ``CommandAck`` -> exit code/text.

No I/O: the shell (``command_client``) sends the command as a Zenoh query to the bridge's
command queryable and hands the reply here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, TypeVar

import msgspec

from skyhold.schemas import messages as m

C = TypeVar("C", bound=m.BusMessage)

#: exit codes of ``skyhold supervisor <command>``
EXIT_OK = 0
EXIT_REJECTED = 1  #: the MCU (or the bridge) refused the command
EXIT_USAGE = 2  #: bad arguments (argparse's own code)
EXIT_TIMEOUT = 3  #: no answer: the unit is not there, or the bridge is down

MODES = ("idle", "manual", "stabilise", "track")


def to_rad(value: float, deg: bool) -> float:
    """An angle or rate given on the command line, in rad (or rad/s)."""
    return math.radians(value) if deg else value


def validated(command: C) -> C:
    """``command`` checked against its schema's bounds (msgspec checks them on decode only);
    raises ``ValueError`` naming the field, e.g. a rate beyond 4 rad/s."""
    try:
        return msgspec.json.decode(msgspec.json.encode(command), type=type(command))
    except msgspec.ValidationError as exc:
        raise ValueError(f"invalid {type(command).__struct_config__.tag}: {exc}") from exc


def set_mode(mode: str, stamp_ns: int) -> m.SetMode:
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; one of {', '.join(MODES)}")
    return validated(m.SetMode(stamp_ns=stamp_ns, mode=mode))  # type: ignore[arg-type]


def set_position(yaw: float, pitch: float, deg: bool, stamp_ns: int) -> m.SetPosition:
    """Manual position setpoint; ``yaw``/``pitch`` in rad, or degrees with ``deg``."""
    cmd = m.SetPosition(stamp_ns=stamp_ns, yaw=to_rad(yaw, deg), pitch=to_rad(pitch, deg))
    return validated(cmd)


def set_rate(yaw: float, pitch: float, deg: bool, stamp_ns: int) -> m.SetRate:
    """LOS rate setpoint; rad/s, or deg/s with ``deg``."""
    cmd = m.SetRate(stamp_ns=stamp_ns, yaw=to_rad(yaw, deg), pitch=to_rad(pitch, deg))
    return validated(cmd)


def param_get(name: str, stamp_ns: int) -> m.ParamGetCommand:
    return m.ParamGetCommand(stamp_ns=stamp_ns, name=name)


def param_set(name: str, value: float, stamp_ns: int) -> m.ParamSetCommand:
    return validated(m.ParamSetCommand(stamp_ns=stamp_ns, name=name, value=value))


def profile_settings(name: str) -> list[tuple[str, float]]:
    """(parameter, value) pairs that put the firmware on control profile ``name``
    (``schemas/profiles.toml``): every parameter any profile names, at this profile's value,
    in an order that never runs the aided tracking gains on the unaided loop: switching
    gyro aiding on comes first (then the gains rise, the integral last); switching it off
    comes last (after the integral and the gains are down). :class:`ProfileError` for an
    unknown profile."""
    from skyhold.schemas.profiles import load_profile, load_profiles

    target = load_profile(name).firmware_params()
    names = sorted({n for p in load_profiles().values() for n in p.params})

    aid_on = target.get("gyro_aid", 0.0) != 0.0

    def rank(n: str) -> int:
        if n == "gyro_aid":
            return 0 if aid_on else 3
        if "_ki" in n:
            return 2 if aid_on else 0
        return 1

    return [(n, target[n]) for n in sorted(names, key=rank)]  # sorted() is stable


def param_list(stamp_ns: int) -> m.ParamListCommand:
    return m.ParamListCommand(stamp_ns=stamp_ns)


def save_params(stamp_ns: int) -> m.SaveParams:
    """Write the parameters in force to the MCU's flash page (the MCU accepts it in IDLE)."""
    return m.SaveParams(stamp_ns=stamp_ns)


def calibrate_gyro(stamp_ns: int) -> m.CalibrateGyro:
    """Re-run the gyro bias calibration (the MCU accepts it in IDLE)."""
    return m.CalibrateGyro(stamp_ns=stamp_ns)


#: what to do about a BAD_STATE answer, for the commands the MCU accepts in IDLE only
_IDLE_ONLY = {"save_params", "calibrate_gyro"}
#: ... and for those it refuses in SAFE or while a fault is latched (docs/serial-protocol.md)
_NOT_WHILE_FAULTED = {"set_mode", "set_position"}


@dataclass(frozen=True)
class Outcome:
    """What the CLI prints and returns for one command."""

    exit_code: int
    text: str  #: one or more lines for a person
    record: dict[str, Any]  #: the same for ``--json``


def _params_text(params: list[m.ParamInfo]) -> list[str]:
    if not params:
        return []
    width = max(len(p.name) for p in params)
    return [
        f"  {p.name:<{width}}  {p.value:.6g} {p.unit}  [{p.minimum:.6g} .. {p.maximum:.6g}]"
        for p in params
    ]


def from_ack(unit: str, command: m.BusMessage, ack: m.CommandAck) -> Outcome:
    """Outcome of an acknowledged command: 0 if accepted, 1 with the reason if not."""
    tag = type(command).__struct_config__.tag
    record: dict[str, Any] = {
        "unit": unit,
        "command": tag,
        "accepted": ack.accepted,
        "reason": ack.reason,
        "reason_code": ack.reason_code,
        "message": ack.message,
        "params": [
            {"name": p.name, "value": p.value, "min": p.minimum, "max": p.maximum, "unit": p.unit}
            for p in ack.params
        ],
    }
    if ack.accepted:
        lines = [f"{unit}: {tag} accepted" + (f" ({ack.message})" if ack.message else "")]
        return Outcome(EXIT_OK, "\n".join(lines + _params_text(ack.params)), record)
    detail = f": {ack.message}" if ack.message else ""
    if tag in _IDLE_ONLY and ack.reason == "bad_state":
        detail = ": the MCU does this in idle only (run 'skyhold supervisor idle' first)"
    elif tag in _NOT_WHILE_FAULTED and ack.reason == "bad_state":
        detail += (
            " (the MCU refuses this in SAFE or while a sensor/limit fault is latched: see "
            "'skyhold supervisor status'; 'skyhold supervisor idle' clears the latch)"
        )
    text = f"{unit}: {tag} rejected, {ack.reason} (code {ack.reason_code}){detail}"
    return Outcome(EXIT_REJECTED, text, record)


def from_error(unit: str, command: m.BusMessage, error: str) -> Outcome:
    """The bridge answered with an error instead of an ack (e.g. undecodable command)."""
    tag = type(command).__struct_config__.tag
    record = {"unit": unit, "command": tag, "accepted": False, "reason": "error", "message": error}
    return Outcome(EXIT_REJECTED, f"{unit}: {tag} failed: {error}", record)


def from_timeout(unit: str, command: m.BusMessage, key: str, timeout_s: float) -> Outcome:
    """No reply at all within the timeout: name the unit so the user can check it."""
    tag = type(command).__struct_config__.tag
    text = (
        f"no answer from unit {unit!r} within {timeout_s:g} s to {tag} (queried {key}): "
        "is its bridge running and connected to this bus?"
    )
    record = {
        "unit": unit,
        "command": tag,
        "accepted": False,
        "reason": "timeout",
        "message": text,
    }
    return Outcome(EXIT_TIMEOUT, text, record)
