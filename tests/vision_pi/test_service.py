"""The service loop: injected publish and clocks; then a real Zenoh session."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from skyhold import bus
from skyhold.camera_model import CameraModel
from skyhold.schemas import keys, messages
from skyhold.supervisor import loadgen
from skyhold.vision_pi.cameras import (
    CameraError,
    CapturedFrame,
    FolderCamera,
    OpenCVCamera,
    SyntheticCamera,
)
from skyhold.vision_pi.service import ROLE, VisionService
from skyhold.vision_pi.synthetic_sky import SkyScene, render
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


def _on_clock(
    camera: Any, clock: FakeClock, publish: Callable[[Any, Any], None], **options: Any
) -> VisionService:
    """A service whose time and sleeps are ``clock``'s (the test steps it, nothing waits)."""
    return VisionService(
        camera,
        Tracker(),
        publish,
        clock_ns=clock.ns,
        monotonic=clock.mono,
        sleep=clock.sleep,
        **options,
    )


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


def _centred_moon(seed: int) -> SyntheticCamera:
    """A 640x480 synthetic camera looking straight at the Moon, no frame pacing."""
    return SyntheticCamera(
        CameraModel.for_mode("640x480"),
        lambda: (1, 0, 0),
        rng=np.random.default_rng(seed),
        sleep=None,
    )


def test_loop_publishes_capture_time_latency_preview_status_and_retries() -> None:
    clock = FakeClock()
    sent: list[tuple[str, Any]] = []
    cam = FlakyCamera(
        clock,
        _centred_moon(seed=0),
    )
    svc = _on_clock(
        cam, clock, lambda t, m: sent.append((t.path, m)), backoff_s=0.5, preview_hz=2.0
    )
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
    assert img is not None, "the preview JPEG does not decode"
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

    svc = _on_clock(Broken(), clock, lambda t, m: sent.append(m))
    obs = svc.step()
    assert obs is not None and not obs.found and obs.reason == "camera_error"
    assert "dtype" in svc.last_error


PROBE_SEQ = 10**9


def test_service_on_a_real_zenoh_session(bus_port: int) -> None:
    model = CameraModel.for_mode("640x480", frame_rate_hz=50.0)
    received: list[messages.TargetObservation] = []

    def observed() -> list[messages.TargetObservation]:
        return [m for m in list(received) if m.seq != PROBE_SEQ]

    sub_role = keys.Role(service="supervisor", subscribes=ROLE.publishes)
    with (
        bus.Bus.open(listening_options(bus_port), sub_role) as listener,
        bus.Bus.open(connecting_options(bus_port), ROLE) as b,
    ):
        listener.subscribe(keys.VISION_TARGET, received.append)
        pubs = {t.path: b.publisher(t) for t in ROLE.publishes}
        # probe until the subscription has reached the publisher (a fixed pause may be too
        # short on a loaded host, and the first observations would be lost), then drop
        # the probes: they carry a seq the service never reaches
        probe = loadgen.target(PROBE_SEQ, time.time_ns())
        deadline = time.monotonic() + 10.0
        while not received and time.monotonic() < deadline:
            pubs[keys.VISION_TARGET.path].put(probe)
            time.sleep(0.05)
        cam = SyntheticCamera(model, lambda: (1.0, 0.0, 0.0), rng=np.random.default_rng(1))
        svc = VisionService(cam, Tracker(), lambda t, m: pubs[t.path].put(m), unit=b.unit)
        svc.run(threading.Event(), max_frames=20)
        deadline = time.monotonic() + 5.0
        while len(observed()) < 20 and time.monotonic() < deadline:
            time.sleep(0.05)
    got = observed()
    assert len(got) == 20
    assert all(m.found and abs(m.u - model.cx) < 0.1 for m in got)  # type: ignore[operator]
    assert all(m.stamp_ns < time.time_ns() for m in got)


# ---------------------------------------------------------------- robustness


def _service(camera: Any, clock: FakeClock, sent: list[tuple[str, Any]]) -> VisionService:
    return _on_clock(
        camera,
        clock,
        lambda t, m: sent.append((t.path, m)),
        backoff_s=0.5,
        backoff_max_s=2.0,
        preview_hz=0.0,
    )


class StallingCamera:
    """A synthetic camera that delivers ``good`` frames per opening, then times out."""

    name = "stalling"

    def __init__(self, clock: FakeClock, good: int) -> None:
        self.clock, self.good, self.opens, self.reads = clock, good, 0, 0
        self.inner = _centred_moon(seed=4)

    def open(self) -> None:
        self.opens += 1
        self.reads = 0
        self.inner.open()

    def read(self) -> CapturedFrame:
        self.clock.t += 0.02
        self.reads += 1
        if self.reads > self.good:
            raise CameraError("no frame for 1.0 s (timeout)")
        f = self.inner.read()
        return CapturedFrame(f.image, self.clock.ns(), f.seq, self.name)

    def close(self) -> None:
        self.inner.close()


def test_a_camera_that_stops_delivering_is_reported_and_reopened() -> None:
    clock = FakeClock()
    sent: list[tuple[str, Any]] = []
    cam = StallingCamera(clock, good=100)  # 2 s of frames, then a stall
    svc = _service(cam, clock, sent)
    while clock.t < 108.0:
        svc.step()
    targets = [m for p, m in sent if p == "vision/target"]
    found = [m for m in targets if m.found]
    errors = [m for m in targets if m.reason == "camera_error"]
    assert found and errors and all(m.u is None and m.v is None for m in errors)
    assert all(not m.found for m in errors)
    # each stall: one camera_error, a re-open after 0.5 s (the back-off restarts after
    # good frames), 2 s of frames: ~2.5 s per cycle
    assert len(errors) == cam.opens - 1 or len(errors) == cam.opens
    assert 3 <= cam.opens <= 4
    statuses = [m for p, m in sent if p == "vision/status"]
    bad = [m for m in statuses if m.state == "camera_error"]
    assert bad and all("timeout" in m.last_error for m in bad)
    assert any(m.state == "running" for m in statuses)
    beats = [m for p, m in sent if p == "vision/heartbeat"]
    assert {b.state for b in beats} == {"ok", "error"}
    assert all(b.detail == "" or "timeout" in b.detail for b in beats)


def test_a_video_that_ends_gives_camera_errors_not_positions(tmp_path: Path) -> None:
    path = tmp_path / "moon.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 10.0, (320, 240))
    rng = np.random.default_rng(3)
    for _ in range(5):
        writer.write(
            cv2.cvtColor(
                render(SkyScene(width=320, height=240, u=150.0, v=120.0), rng), cv2.COLOR_GRAY2BGR
            )
        )
    writer.release()
    clock = FakeClock()
    sent: list[tuple[str, Any]] = []
    svc = _service(OpenCVCamera(str(path)), clock, sent)
    for _ in range(6):
        svc.step()
    targets = [m for p, m in sent if p == "vision/target"]
    assert [m.found for m in targets] == [True] * 5 + [False]
    assert targets[-1].reason == "camera_error" and targets[-1].u is None
    assert "end of video" in svc.last_error
    assert svc.status(clock.mono()).state == "camera_error"
    clock.t += 0.1
    assert svc.step() is None  # waiting out the back-off, no observation invented


def test_a_corrupt_image_in_a_folder_is_reported_by_path_and_skipped(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    cv2.imwrite(str(tmp_path / "a.png"), render(SkyScene(u=100.0), rng))
    good = (tmp_path / "a.png").read_bytes()
    (tmp_path / "b.png").write_bytes(good[: len(good) // 3])  # truncated PNG
    cv2.imwrite(str(tmp_path / "c.png"), render(SkyScene(u=200.0), rng))
    clock = FakeClock()
    sent: list[tuple[str, Any]] = []
    svc = _service(FolderCamera(str(tmp_path)), clock, sent)
    obs = [svc.step() for _ in range(4)]
    assert [o.reason if o else None for o in obs] == ["ok", "unreadable", "ok", "camera_error"]
    assert obs[0] is not None and obs[0].u is not None and abs(obs[0].u - 100.0) < 0.1
    assert obs[2] is not None and obs[2].u is not None and abs(obs[2].u - 200.0) < 0.1
    assert obs[1] is not None and obs[1].u is None
    assert "no more images" in svc.last_error
    assert [o.seq for o in obs if o] == [0, 1, 2, 3]


class BlockingCamera:
    """Delivers ``good`` frames per opening, then its read blocks (a hung V4L2 device or
    picamera2 request) until the test releases it."""

    name = "blocking"

    def __init__(self, good: int) -> None:
        self.good, self.opens, self.reads, self.closes = good, 0, 0, 0
        self.release = threading.Event()
        self.inner = _centred_moon(seed=6)

    def open(self) -> None:
        self.opens += 1
        self.reads = 0
        self.inner.open()

    def read(self) -> CapturedFrame:
        self.reads += 1
        if self.reads > self.good:
            self.release.wait(10.0)  # bounded, so a failing test cannot hang
            raise CameraError("released")
        time.sleep(0.01)
        f = self.inner.read()
        return CapturedFrame(f.image, time.time_ns(), f.seq, self.name)

    def close(self) -> None:
        self.closes += 1


def test_a_camera_read_that_blocks_is_a_camera_error_and_the_loop_goes_on() -> None:
    cam = BlockingCamera(good=5)
    sent: list[tuple[str, Any]] = []
    svc = VisionService(
        cam,
        Tracker(),
        lambda t, m: sent.append((t.path, m)),
        status_period_s=0.1,
        backoff_s=0.2,
        read_timeout_s=0.4,
    )
    stop = threading.Event()
    loop = threading.Thread(target=svc.run, args=(stop,), daemon=True)

    def seen() -> bool:  # a read blocked twice, and a status/heartbeat record of it
        statuses = [m for p, m in list(sent) if p == "vision/status"]
        beats = [m for p, m in list(sent) if p == "vision/heartbeat"]
        return (
            cam.opens >= 2
            and len(statuses) >= 15
            and any(m.state == "camera_error" for m in statuses)
            and any(m.state == "error" and "blocked" in m.detail for m in beats)
            and any(m.state == "ok" for m in beats)
        )

    loop.start()
    try:
        # until seen (~1.5 s), bounded: a fixed pause may be too short on a loaded host
        _until(seen, 10.0)
    finally:
        # what the loop published while reads blocked: releasing the camera below makes
        # the read in progress fail with "released", which the loop may still report
        blocked = list(sent)
        t0 = time.monotonic()
        stop.set()
        cam.release.set()
        loop.join(5.0)
    assert not loop.is_alive()
    assert time.monotonic() - t0 < 3.5  # stopped promptly, the blocked read abandoned
    targets = [m for p, m in blocked if p == "vision/target"]
    errors = [m for m in targets if m.reason == "camera_error"]
    assert any(m.found for m in targets)
    assert errors and all(m.u is None and not m.found for m in errors)
    assert cam.opens >= 2  # re-opened after the back-off, and blocked again
    statuses = [m for p, m in blocked if p == "vision/status"]
    # from the first open on: a status due while that open is still pending (a loaded
    # host) says camera_error with no error yet
    opened = [i for i, m in enumerate(statuses) if m.state == "running"]
    assert opened, statuses
    bad = [m for m in statuses[opened[0] :] if m.state == "camera_error"]
    assert bad and all("blocked" in m.last_error for m in bad)
    # status kept coming while the read was blocked: ~10 per second
    assert len(statuses) >= 15
    beats = [m for p, m in blocked if p == "vision/heartbeat"]
    assert any(m.state == "error" and "blocked" in m.detail for m in beats)
    assert any(m.state == "ok" for m in beats)


class HangingOpenCamera:
    """A synthetic camera whose ``open()`` blocks until the test sets ``release`` (a hung
    V4L2 device or stalled network stream cannot be produced here), then succeeds, or
    raises if ``fail`` is set. Counts opens, concurrent opens and closes."""

    name = "hanging-open"

    def __init__(self) -> None:
        self.release = threading.Event()
        self.fail = False
        self.opened = threading.Event()
        self.opens = self.closes = self.pending = self.max_pending = 0
        self._lock = threading.Lock()
        self.inner = _centred_moon(seed=8)

    def open(self) -> None:
        with self._lock:
            self.opens += 1
            self.pending += 1
            self.max_pending = max(self.max_pending, self.pending)
        try:
            self.release.wait(10.0)  # bounded, so a failing test cannot hang
            if self.fail:
                raise CameraError("device vanished")
            self.inner.open()
            self.opened.set()
        finally:
            with self._lock:
                self.pending -= 1

    def read(self) -> CapturedFrame:
        time.sleep(0.01)
        return self.inner.read()

    def close(self) -> None:
        self.closes += 1
        self.inner.close()


def _until(cond: Any, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def _running(svc: VisionService) -> tuple[threading.Event, threading.Thread]:
    stop = threading.Event()
    loop = threading.Thread(target=svc.run, args=(stop,), daemon=True)
    loop.start()
    return stop, loop


def _hanging_open_service(cam: HangingOpenCamera, sent: list[tuple[str, Any]]) -> VisionService:
    """Wall-clock service with a 0.3 s open timeout and a short back-off."""
    return VisionService(
        cam,
        Tracker(),
        lambda t, m: sent.append((t.path, m)),
        status_period_s=0.1,
        backoff_s=0.2,
        backoff_max_s=0.4,
        open_timeout_s=0.3,
    )


def test_a_camera_open_that_blocks_is_a_camera_error_and_is_adopted_when_it_returns() -> None:
    cam = HangingOpenCamera()
    sent: list[tuple[str, Any]] = []
    svc = _hanging_open_service(cam, sent)
    stop, loop = _running(svc)
    t0 = time.monotonic()
    try:

        def statuses() -> list[Any]:
            return [m for p, m in list(sent) if p == "vision/status"]

        def errors() -> list[Any]:
            return [m for p, m in list(sent) if p == "vision/target" and m.reason == "camera_error"]

        assert _until(
            lambda: any("open timed out after 0.3 s" in m.last_error for m in statuses()), 2.0
        )
        assert time.monotonic() - t0 < 1.5
        assert _until(lambda: len(errors()) >= 3, 5.0)  # retried, still blocked
        assert cam.opens == 1  # each retry waited on the pending open, none started
        assert "pending for" in svc.last_error
        bad = [m for m in statuses() if m.state == "camera_error"]
        assert len(bad) >= 5  # status kept coming while open() was blocked
        assert all(m.last_error for m in bad)  # an error state always says which error
        # before the first open timed out: opening, not an error with nothing to say
        first = statuses()[0]
        assert first.state == "opening" and first.last_error == "", first
        beats = [m for p, m in list(sent) if p == "vision/heartbeat"]
        assert beats[0].state == "degraded" and beats[0].detail == "camera opening"
        assert any(b.state == "error" and "open timed out" in b.detail for b in beats)
        assert all(m.u is None and not m.found for m in errors())

        cam.release.set()  # the device answers late: its camera is used, not re-opened
        assert _until(lambda: svc.frames >= 5, 5.0)
    finally:
        stop.set()
        cam.release.set()
        loop.join(5.0)
    assert not loop.is_alive()
    assert cam.opens == 1 and cam.max_pending == 1
    assert cam.closes == 1  # by run() at the end, as for any open camera
    found = [m for p, m in sent if p == "vision/target" and m.found]
    assert len(found) >= 5 and all(abs(m.u - 319.5) < 0.1 for m in found)
    assert any(m.state == "running" for p, m in sent if p == "vision/status")


def test_an_open_that_fails_late_is_reported_then_a_fresh_open_is_started() -> None:
    cam = HangingOpenCamera()
    cam.fail = True
    sent: list[tuple[str, Any]] = []
    svc = _hanging_open_service(cam, sent)
    stop, loop = _running(svc)
    try:
        assert _until(lambda: "open timed out" in svc.last_error, 2.0)
        cam.release.set()  # the pending open now raises; the next attempt reports it
        assert _until(lambda: "device vanished" in svc.last_error, 3.0)
        assert _until(lambda: cam.opens >= 2, 3.0)  # a fresh open, after the old ended
        cam.fail = False
        assert _until(lambda: svc.frames >= 3, 5.0)
    finally:
        stop.set()
        cam.release.set()
        loop.join(5.0)
    assert not loop.is_alive()
    assert cam.max_pending == 1


def test_a_camera_that_opens_after_shutdown_is_closed() -> None:
    cam = HangingOpenCamera()
    svc = VisionService(
        cam, Tracker(), lambda t, m: None, status_period_s=0.1, backoff_s=0.2, open_timeout_s=0.2
    )
    stop, loop = _running(svc)
    try:
        assert _until(lambda: "open timed out" in svc.last_error, 2.0)
    finally:
        stop.set()
        loop.join(5.0)
    assert not loop.is_alive() and cam.closes == 0
    cam.release.set()  # returns after the service has stopped: the open thread closes it
    assert _until(lambda: cam.closes == 1, 3.0)
    assert cam.opens == 1


def test_a_camera_that_opened_late_but_was_not_yet_adopted_is_closed_at_shutdown() -> None:
    clock = FakeClock()
    sent: list[tuple[str, Any]] = []
    cam = HangingOpenCamera()
    svc = _on_clock(
        cam, clock, lambda t, m: sent.append((t.path, m)), backoff_s=0.5, open_timeout_s=0.2
    )
    obs = svc.step()
    assert obs is not None and obs.reason == "camera_error"
    assert svc.last_error == "camera open timed out after 0.2 s"
    cam.release.set()
    assert cam.opened.wait(3.0)  # opened during the back-off, not used yet
    stop = threading.Event()
    stop.set()
    svc.run(stop)  # stops at once; the late-opened camera must not stay open
    assert cam.closes == 1 and cam.opens == 1


def test_frames_go_through_numpy_while_the_kernels_compile(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A call to a numba kernel that another thread is compiling waits for the whole
    compile (7 s here on a fresh install, longer than the 10 s watchdog on a slow
    board): until the warm-up is done the loop uses the numpy versions, then it
    switches, between frames, on its own thread."""
    from skyhold.vision_pi import detector, disc_refine, step_ramp

    if detector.COMPILED_SEARCH is None:
        pytest.skip("numba is not installed: numpy throughout")
    release = threading.Event()
    compiling: list[bool] = []
    real_warm_up = detector.warm_up

    def slow_warm_up() -> None:
        release.wait(10.0)  # the test decides when "compiling" ends
        real_warm_up()

    warmed = threading.Event()
    real_refine_warm_up = disc_refine.warm_up

    def refine_warm_up() -> None:
        real_refine_warm_up()
        warmed.set()

    monkeypatch.setattr(detector, "warm_up", slow_warm_up)
    monkeypatch.setattr(disc_refine, "warm_up", refine_warm_up)
    real_process = Tracker.process

    def spy(self: Tracker, frame: Any) -> Any:
        compiling.append(step_ramp._SEARCH is not step_ramp.COMPILED_SEARCH)
        if len(compiling) == 5:
            release.set()
        if len(compiling) == 6:
            assert warmed.wait(30.0)  # the warm-up is done before the next frames
        return real_process(self, frame)

    monkeypatch.setattr(Tracker, "process", spy)
    sent: list[tuple[str, Any]] = []
    svc = VisionService(_centred_moon(3), Tracker(), lambda t, m: sent.append((t.path, m)))
    svc.run(threading.Event(), max_frames=12)
    found = [m.found for p, m in sent if p == keys.VISION_TARGET.path]
    assert len(found) == 12 and all(found)
    assert compiling[:5] == [True] * 5  # numpy while the warm-up ran
    assert compiling[-1] is False, compiling  # the compiled kernel once it was done
    assert step_ramp._SEARCH is step_ramp.COMPILED_SEARCH  # restored for what runs next
    assert disc_refine._CIRCLE is not None


def test_frames_are_decoded_by_the_input_curve_before_the_tracker() -> None:
    """``--gamma srgb``: the tracker gets the frame decoded by input_curve.decode (the
    function ``skyhold vision detect`` uses), the preview the frame as captured."""
    from skyhold.vision_pi.input_curve import SRGB, decode

    captured: list[NDArray[Any]] = []
    tracked: list[NDArray[Any]] = []

    class Recording:
        name = "recording"

        def __init__(self) -> None:
            self.inner = _centred_moon(seed=6)

        def open(self) -> None:
            self.inner.open()

        def read(self) -> CapturedFrame:
            f = self.inner.read()
            captured.append(f.image)
            return f

        def close(self) -> None:
            self.inner.close()

    class Spy(Tracker):
        def process(self, frame: NDArray[np.generic]) -> Any:
            tracked.append(frame)
            return super().process(frame)

    sent: list[tuple[str, Any]] = []
    clock = FakeClock()
    svc = VisionService(
        Recording(),
        Spy(),
        lambda t, m: sent.append((t.path, m)),
        clock_ns=clock.ns,
        monotonic=clock.mono,
        sleep=clock.sleep,
        input_curve=SRGB,
    )
    for _ in range(3):
        svc.step()
    assert len(tracked) == len(captured) == 3
    for raw, seen in zip(captured, tracked, strict=True):
        assert raw.dtype == np.uint8 and seen.dtype == np.uint16
        np.testing.assert_array_equal(seen, decode(raw, SRGB))
    targets = [m for p, m in sent if p == "vision/target"]
    assert len(targets) == 3 and all(m.found for m in targets)
    preview = next(m for p, m in sent if p == "vision/preview")
    img: Any = cv2.imdecode(np.frombuffer(preview.data, np.uint8), cv2.IMREAD_GRAYSCALE)
    # the sky's level as captured (a decoded frame's preview is scaled to its maximum)
    small: Any = cv2.resize(captured[0], (320, 240), interpolation=cv2.INTER_AREA)
    assert abs(float(np.median(img)) - float(np.median(small))) <= 3.0
