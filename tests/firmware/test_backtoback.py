"""The C core against the retired Python firmware: same sensor counts in, same duties out.

The Python firmware is kept as a test-only reference in tests/reference/. Inputs stay
where both agree by design (inside the braking zones, pots away from 0/4095, no target
jumps, duty slew limit out of reach for random inputs).

Tolerance 1e-4 relative + 2e-5 absolute, unchanged for the fixed-point core: its
quantisation (firmware/core/include/skyhold_core.h) is far below the absolute term. A duty
count is 1.2e-7, each rounded product adds <= 0.5 count, the integrator keeps 2^-8 count
(4.7e-10 duty; even a rounding error of the same sign every tick adds < 2e-6 over these
6000 ticks), rates are 8.1e-9 rad/s counts (x kp 7.7 -> 6e-8 duty) and the gyro bias is
exact to 2^-15 LSB. Measured: the largest deviation uses 48 % of the tolerance (random
counts) and 40 % (closed loop), float32 rounding of the parameters included.

Both run the ``paper`` control profile ([paper.params] of schemas/profiles.toml): the
retired firmware predates the skyhold elements (#16), which the profile switches off.
"""

from __future__ import annotations

import math
import random
import tomllib
from pathlib import Path

import pytest

from skyhold.plant_emulator.fwcore import FirmwareCore
from skyhold.plant_emulator.io_types import SensorFrame
from skyhold.schemas.serial_protocol import (
    Command,
    CommandCode,
    Heartbeat,
    Message,
    Mode,
    Target,
)
from tests.reference.firmware import Firmware

K = math.radians(1 / 131)
CPR = 690.2456
PAPER = {
    k: float(v)
    for k, v in tomllib.loads(
        (Path(__file__).resolve().parents[2] / "schemas" / "profiles.toml").read_text()
    )["paper"]["params"].items()
}


def _close(c: float, p: float, what: str) -> None:
    assert abs(c - p) <= 1e-4 * abs(p) + 2e-5, (what, c, p)


def _both(params: dict[str, float]) -> tuple[FirmwareCore, Firmware]:
    """The core and the reference, both with the paper profile under ``params``."""
    p = {**PAPER, **params}
    return FirmwareCore(p), Firmware(p)


def _send(core: FirmwareCore, py: Firmware, msg: Message) -> None:
    rc = core.receive(msg)
    rp = py.receive(msg)
    assert len(rc) == len(rp)
    for a, b in zip(rc, rp, strict=True):
        if hasattr(a, "result"):
            assert a.result == getattr(b, "result", None), (msg, a, b)


def _counts(x: float) -> int:
    return max(-32767, min(32767, round(x / K)))


@pytest.mark.parametrize("secant", [0.0, 1.0])
def test_closed_loop_recording_stabilise_manual_track(secant: float) -> None:
    """A simple plant driven by the C core; both firmwares see the recorded counts."""
    # a SET_POSITION step reverses the saturated duty in one tick: firmware.py has no slew
    # limit, so it is out of reach here (the slew limit has its own test)
    core, py = _both({"secant_comp": secant, "duty_slew_per_s": 100000.0})
    psi, theta, wz, wy = 0.0, 0.0, 0.0, 0.0
    dt = 1e-3
    rnd = random.Random(3)
    ticks = 0
    peak = 0.0
    for k in range(6000):
        if k == 1100:
            _send(core, py, Command(1, CommandCode.SET_MODE, Mode.STABILISE, 0.0, 0.0))
            _send(core, py, Command(2, CommandCode.SET_RATE, Mode.IDLE, 0.3, -0.2))
        if k == 2500:
            _send(core, py, Command(3, CommandCode.SET_POSITION, Mode.IDLE, -0.4, 0.6))
        if k == 4000:
            _send(core, py, Command(4, CommandCode.SET_MODE, Mode.TRACK, 0.0, 0.0))
        if k >= 4000 and k % 33 == 0:
            u = 320.0 + 40.0 * math.sin(k * 1e-3) + rnd.uniform(-0.5, 0.5)
            v = 240.0 - 30.0 * math.cos(k * 1e-3)
            _send(core, py, Target(k, u, v, 640, 480, True, 20_000))
        if k % 100 == 0:
            _send(core, py, Heartbeat(k, 0))
        base = 0.05 * math.sin(2 * math.pi * 1.5 * k * dt)
        frame = SensorFrame(
            (_counts(0.001), _counts(wy) + 3, _counts(wz + base) - 4),
            (_counts(0.0), _counts(0.0), _counts(base)),
            2048 + round(psi * CPR),
            2048 + round(theta * CPR),
        )
        dc = core.step(frame)
        dp = py.step(frame)
        _close(dc.duty_yaw, dp.duty_yaw, f"yaw tick {k}")
        _close(dc.duty_pitch, dp.duty_pitch, f"pitch tick {k}")
        peak = max(peak, abs(dc.duty_yaw), abs(dc.duty_pitch))
        # plant: torque -> rate with friction, rate -> angle
        wz += (40.0 * dc.duty_yaw - 8.0 * wz) * dt
        wy += (60.0 * dc.duty_pitch - 8.0 * wy) * dt
        psi += wz * dt
        theta += wy * dt
        ticks += 1
    assert core.mode == Mode.TRACK and py.mode == Mode.TRACK
    assert ticks == 6000 and peak > 0.5


def test_random_counts_in_stabilise() -> None:
    core, py = _both({"duty_slew_per_s": 100000.0})
    rnd = random.Random(11)
    still = SensorFrame((40, -25, 13), (5, 6, 7), 2048, 2048)
    for _ in range(1000):
        core.step(still)
        py.step(still)
    _send(core, py, Command(1, CommandCode.SET_MODE, Mode.STABILISE, 0.0, 0.0))
    for k in range(4000):
        if k % 50 == 0:
            _send(core, py, Heartbeat(k, 0))
        if k % 500 == 0:
            a, b = rnd.uniform(-1, 1), rnd.uniform(-1, 1)
            _send(core, py, Command(2, CommandCode.SET_RATE, Mode.IDLE, a, b))
        frame = SensorFrame(
            (rnd.randint(-800, 800), rnd.randint(-800, 800), rnd.randint(-800, 800)),
            (rnd.randint(-3000, 3000), rnd.randint(-3000, 3000), rnd.randint(-3000, 3000)),
            rnd.randint(2048 - 1700, 2048 + 1700),
            rnd.randint(2048 - 800, 2048 + 800),
        )
        dc, dp = core.step(frame), py.step(frame)
        assert core.mode == Mode.STABILISE
        _close(dc.duty_yaw, dp.duty_yaw, f"yaw tick {k}")
        _close(dc.duty_pitch, dp.duty_pitch, f"pitch tick {k}")
