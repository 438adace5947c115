"""The service loop: injected publish and clocks; then a real Zenoh session."""

from __future__ import annotations

import threading
import time
from typing import Any

import cv2
import numpy as np

from skyhold import bus
from skyhold.camera_model import CameraModel
from skyhold.schemas import keys, messages
from skyhold.vision_pi.cameras import CameraError, CapturedFrame, SyntheticCamera
from skyhold.vision_pi.service import ROLE, VisionService
from skyhold.vision_pi.tracker import Tracker
from tests.conftest import connecting_options, listening_options


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def mono(self) -> float:
        return self.t

    def ns(self) -> int:
        return int(self.t * 1e9)

    def sleep(self, dt: float) -> None:
        self.t += dt


class FlakyCamera:
    """Opens only on the third attempt; delivers frames stamped 5 ms in the past."""

    name = "flaky"

    def __init__(self, clock: FakeClock, inner: SyntheticCamera) -> None:
        self.clock, self.inner, self.attempts = clock, inner, 0

    def open(self) -> None:
        self.attempts += 1
        if self.attempts < 3:
            raise CameraError("no camera on /dev/video9")
        self.inner.open()

    def read(self) -> CapturedFrame:
        f = self.inner.read()
        self.clock.t += 0.01
        return CapturedFrame(f.image, self.clock.ns() - 5_000_000, f.seq * 2, "flaky")

    def close(self) -> None:
        self.inner.close()


def test_loop_publishes_capture_time_latency_preview_status_and_retries() -> None:
    clock = FakeClock()
    sent: list[tuple[str, Any]] = []
    cam = FlakyCamera(clock, SyntheticCamera(CameraModel.for_mode("640x480"), lambda: (1, 0, 0),
                                             rng=np.random.default_rng(0), sleep=None))
    svc = VisionService(cam, Tracker(), lambda t, m: sent.append((t.path, m)),
                        clock_ns=clock.ns, monotonic=clock.mono, sleep=clock.sleep,
                        backoff_s=0.5, preview_hz=2.0)
    for _ in range(200):
        svc.step()
    targets = [m for p, m in sent if p == "vision/target"]
    errors = [m for m in targets if m.reason == "camera_error"]
    good = [m for m in targets if m.found]
    assert len(errors) == 2 and all(m.u is None for m in errors)
    assert cam.attempts == 3  # retried after 0.5 s then 1.0 s back-off
    assert len(good) > 150
    assert all(abs(m.latency_s - 0.005) < 1e-6 for m in good)
    assert good[1].stamp_ns - good[0].stamp_ns == 10_000_000  # capture times, 10 ms apart
    assert [m.seq for m in targets] == list(range(len(targets)))
    previews = [m for p, m in sent if p == "vision/preview"]
    assert 3 <= len(previews) <= 5  # ~2 Hz over ~2 s
    img = cv2.imdecode(np.frombuffer(previews[0].data, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (240, 320, 3)
    statuses = [m for p, m in sent if p == "vision/status"]
    assert statuses[0].state == "camera_error" and "video9" in statuses[0].last_error
    assert statuses[-1].state == "running" and statuses[-1].drops > 100  # seq gaps of 1
    assert 80 < statuses[-1].fps < 120
    beats = [m for p, m in sent if p == "vision/heartbeat"]
    assert beats and beats[-1].state == "ok"
    for m in targets + statuses:
        assert msgspec_roundtrip(m)


def msgspec_roundtrip(m: Any) -> bool:
    import msgspec

    return bool(msgspec.json.decode(msgspec.json.encode(m), type=type(m)) == m)


def test_bad_frame_keeps_the_service_running() -> None:
    clock = FakeClock()
    sent: list[Any] = []

    class Broken:
        name = "broken"

        def open(self) -> None: ...

        def read(self) -> CapturedFrame:
            return CapturedFrame(np.zeros((3, 3), np.float32), clock.ns(), 0)

        def close(self) -> None: ...

    svc = VisionService(Broken(), Tracker(), lambda t, m: sent.append(m), clock_ns=clock.ns,
                        monotonic=clock.mono, sleep=clock.sleep)
    obs = svc.step()
    assert obs is not None and not obs.found and obs.reason == "camera_error"
    assert "dtype" in svc.last_error


def test_service_on_a_real_zenoh_session(bus_port: int) -> None:
    model = CameraModel.for_mode("640x480", frame_rate_hz=50.0)
    received: list[messages.TargetObservation] = []
    sub_role = keys.Role(service="supervisor", subscribes=ROLE.publishes)
    with bus.Bus.open(listening_options(bus_port), sub_role) as listener, \
            bus.Bus.open(connecting_options(bus_port), ROLE) as b:
        listener.subscribe(keys.VISION_TARGET, received.append)
        time.sleep(0.5)
        pubs = {t.path: b.publisher(t) for t in ROLE.publishes}
        cam = SyntheticCamera(model, lambda: (1.0, 0.0, 0.0), rng=np.random.default_rng(1))
        svc = VisionService(cam, Tracker(), lambda t, m: pubs[t.path].put(m), unit=b.unit)
        svc.run(threading.Event(), max_frames=20)
        deadline = time.monotonic() + 5.0
        while len(received) < 20 and time.monotonic() < deadline:
            time.sleep(0.05)
    assert len(received) == 20
    assert all(m.found and abs(m.u - model.cx) < 0.1 for m in received)  # type: ignore[operator]
    assert all(m.stamp_ns < time.time_ns() for m in received)
