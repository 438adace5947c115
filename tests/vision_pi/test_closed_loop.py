"""Closed loop with real processes: ``skyhold emulator serve`` (no base motion) +
``skyhold bridge`` + ``skyhold vision --camera synthetic`` + this test's bus session,
all on explicit tcp/127.0.0.1 free ports with multicast scouting off.

A manual position command turns the gimbals by 1 deg in yaw and 0.5 deg in pitch: the
line of sight really moves, and the Moon the synthetic camera renders must move with it.
Each published observation is compared with where the camera model puts the ground
truth's target direction (``CameraModel.direction_to_pixel(truth.target_p)``) at the
observation's capture time.
"""

from __future__ import annotations

import bisect
import math
import time
from collections.abc import Iterator
from typing import Any

import pytest

from skyhold import bus
from skyhold.camera_model import CameraModel
from skyhold.schemas import keys
from skyhold.schemas import messages as m
from tests.mcu_bridge.procs import PY, Proc, bridge, emulator, free_port

pytestmark = pytest.mark.timeout(60)

MODE = "640x480"
FPS = 30.0
#: truth to rendered frame: truth period (10 ms) + bus latency, which on a loaded 2-core
#: host reaches tens of ms (ns)
LATENCY_NS = 150_000_000
ROLE = keys.Role(
    service="supervisor",
    subscribes=(keys.EMULATOR_TRUTH, keys.VISION_TARGET, keys.VISION_STATUS),
    queries=(keys.BRIDGE_COMMAND,),
)


class Session:
    """The test's bus session: listens on ``tcp/127.0.0.1:port`` and records messages."""

    def __init__(self, port: int, unit: str) -> None:
        self.bus = bus.Bus.open(bus.BusOptions(listen=[f"tcp/127.0.0.1:{port}"], unit=unit), ROLE)
        self.truth: list[m.GroundTruth] = []
        self.obs: list[m.TargetObservation] = []
        self.status: list[m.VisionStatus] = []
        self.bus.subscribe(keys.EMULATOR_TRUTH, self.truth.append)
        self.bus.subscribe(keys.VISION_TARGET, self.obs.append)
        self.bus.subscribe(keys.VISION_STATUS, self.status.append)

    def wait(self, what: Any, timeout_s: float, why: str) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if what():
                return
            time.sleep(0.05)
        raise AssertionError(f"timed out after {timeout_s} s waiting for {why}")

    def command(self, cmd: Any, timeout_s: float = 3.0) -> m.CommandAck | None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            ack = self.bus.query(keys.BRIDGE_COMMAND, cmd, timeout_s=deadline - time.monotonic())
            if ack is not None:
                return ack  # type: ignore[no-any-return]
            time.sleep(0.05)
        return None


def vision(zenoh_port: int, unit: str) -> Proc:
    """``skyhold vision --camera synthetic`` connected to the test's bus."""
    return Proc(
        [
            PY,
            "-m",
            "skyhold",
            "vision",
            "--camera",
            "synthetic",
            "--mode-size",
            MODE,
            "--fps",
            str(FPS),
            "--preview-hz",
            "0",
            "--connect",
            f"tcp/127.0.0.1:{zenoh_port}",
            "--listen",
            f"tcp/127.0.0.1:{free_port()}",
            "--unit",
            unit,
            "-q",
        ]
    )


@pytest.fixture
def stack() -> Iterator[tuple[Session, list[Proc]]]:
    unit, zport, sport = "vloop", free_port(), free_port()
    session = Session(zport, unit)
    procs: list[Proc] = []
    try:
        procs.append(
            emulator(
                sport,
                zport,
                unit,
                "--base",
                "none",
                "--target-offset",
                "0.3,0.2",
                "--truth-hz",
                "100",
            )
        )
        procs.append(bridge(f"socket://127.0.0.1:{sport}", zport, unit))
        procs.append(vision(zport, unit))
        yield session, procs
    finally:
        for p in reversed(procs):
            p.stop()
        session.bus.close()


def _predicted(model: CameraModel, t: m.GroundTruth) -> tuple[float, float]:
    px = model.direction_to_pixel(t.target_p)
    assert px is not None
    return px


def test_observation_follows_the_moved_line_of_sight(
    stack: tuple[Session, list[Proc]],
) -> None:
    s, procs = stack
    model = CameraModel.for_mode(MODE, frame_rate_hz=FPS)
    s.wait(
        lambda: len(s.truth) > 10 and sum(o.found for o in s.obs) > 15,
        20,
        "ground truth and found observations",
    )
    # SetPosition only sets the setpoint: the firmware moves in MANUAL mode
    deadline = time.monotonic() + 15.0
    while True:  # the bridge may still be connecting to the emulator's serial port
        ack = s.command(m.SetMode(stamp_ns=time.time_ns(), mode="manual"))
        if ack is None or ack.reason != "link_down" or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    assert ack is not None and ack.accepted, ack
    ack = s.command(
        m.SetPosition(stamp_ns=time.time_ns(), yaw=math.radians(1.0), pitch=math.radians(0.5))
    )
    assert ack is not None and ack.accepted, ack
    t_cmd = time.time_ns()

    def settled() -> bool:  # gimbals at the setpoint and the predicted pixel still
        recent = s.truth[-50:]
        if len(recent) < 50 or recent[0].stamp_ns < t_cmd:
            return False
        at = abs(recent[-1].psi - math.radians(1.0)) < 1e-3
        a, b = _predicted(model, recent[0]), _predicted(model, recent[-1])
        return at and math.hypot(a[0] - b[0], a[1] - b[1]) < 0.1

    s.wait(settled, 15, "the gimbals to settle")
    t_still = s.truth[-1].stamp_ns  # still for the 0.5 s before, and from now on

    def enough() -> bool:  # at a loaded host's frame rate too: wait for frames, not time
        found = [o for o in s.obs if o.found]
        return len(found) >= 120 and sum(o.stamp_ns > t_still for o in found) >= 5

    s.wait(enough, 15, "observations after the gimbals settled")
    truth, obs = list(s.truth), [o for o in s.obs if o.found]
    stamps = [t.stamp_ns for t in truth]
    for p in procs:
        assert p.p.poll() is None, p.output()

    # every observation against the ground truth at its capture time: the camera renders
    # the latest truth it has received, so the match is the truth published within the
    # LATENCY_NS before capture (truth period 10 ms + bus latency) that fits best; while
    # the gimbals slew, the LOS moves up to ~10 px per 50 ms, so a wrong match shows
    moving = 0
    checked = 0
    for o in obs:
        k = bisect.bisect_right(stamps, o.stamp_ns)
        j = bisect.bisect_left(stamps, o.stamp_ns - LATENCY_NS)
        if j == 0 or k >= len(truth) or j >= k:  # j >= k: a truth gap (loaded machine)
            continue
        preds = [_predicted(model, t) for t in truth[j:k]]
        errs = [math.hypot(o.u - pu, o.v - pv) for pu, pv in preds]  # type: ignore[operator]
        assert min(errs) < 0.1, (o, preds)
        span = math.hypot(preds[0][0] - preds[-1][0], preds[0][1] - preds[-1][1])
        moving += span > 3.0  # > 1 px per 50 ms
        checked += 1
    assert checked > 100
    assert moving >= 5  # observations taken while the LOS slewed > 1 px per 50 ms

    # and the move itself: before vs after, observation against the camera model
    before = [o for o in obs if o.stamp_ns < t_cmd - 0.1e9][-5:]
    after = [o for o in obs if o.stamp_ns > t_still - 0.4e9][-5:]
    assert len(before) == 5 and len(after) == 5

    def mean_prediction(group: list[m.TargetObservation]) -> tuple[float, float]:
        """The camera model's pixel of the truth published just before each capture."""
        preds = [
            _predicted(model, truth[bisect.bisect_right(stamps, o.stamp_ns) - 1]) for o in group
        ]
        return sum(p[0] for p in preds) / len(preds), sum(p[1] for p in preds) / len(preds)

    p0, p1 = mean_prediction(before), mean_prediction(after)
    du_obs = sum(o.u for o in after) / 5 - sum(o.u for o in before) / 5  # type: ignore[misc]
    dv_obs = sum(o.v for o in after) / 5 - sum(o.v for o in before) / 5  # type: ignore[misc]
    du, dv = p1[0] - p0[0], p1[1] - p0[1]
    # 1 deg yaw ~ 78 px, 0.5 deg pitch ~ 39 px at 640x480 with the 25 mm lens
    assert math.hypot(du, dv) > 60.0
    assert du_obs == pytest.approx(du, abs=0.1)
    assert dv_obs == pytest.approx(dv, abs=0.1)
    assert s.status and s.status[-1].state == "running"
