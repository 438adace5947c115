"""Valid bus messages for supervisor tests."""

from __future__ import annotations

import msgspec

from skyhold.schemas import messages as m
from skyhold.supervisor.recorder import RawSample

TELEMETRY = "skyhold.McuTelemetry"


def telemetry(seq: int, stamp_ns: int, **over: object) -> m.McuTelemetry:
    fields: dict[str, object] = dict(
        seq=seq,
        stamp_ns=stamp_ns,
        mcu_time_us=seq * 1000,
        mode="track",
        faults=0,
        psi=0.1,
        theta=0.2,
        rate_px=0.0,
        rate_py=0.01,
        rate_pz=-0.01,
        rate_bx=0.0,
        rate_by=0.3,
        rate_bz=0.0,
        rate_cmd_yaw=0.0,
        rate_cmd_pitch=0.0,
        pos_cmd_yaw=0.0,
        pos_cmd_pitch=0.0,
        motor_yaw=0.1,
        motor_pitch=-0.1,
        track_err_yaw=1e-4,
        track_err_pitch=-2e-4,
    )
    fields.update(over)
    return m.McuTelemetry(**fields)  # type: ignore[arg-type]


def sample(key: str, msg: object, recv_ns: int, schema: str | None = None) -> RawSample:
    name = schema or m.schema_name(type(msg))
    return RawSample(key, msgspec.json.encode(msg), name, recv_ns)
