"""The vision service loop: camera -> tracker -> bus messages.

:class:`VisionService` is written against an injected ``publish(topic, message)`` and
injected clocks, so it runs in tests without a bus; :func:`run` wires it to
:class:`skyhold.bus.Bus`. Every frame gives one ``TargetObservation`` stamped with the
frame's capture time (not the publication time) and its processing latency; a JPEG
preview goes out at ``preview_hz``; ``VisionStatus`` and a heartbeat once a second. A
camera error gives a ``camera_error`` observation and a re-open with back-off
(``backoff_s`` doubling up to ``backoff_max_s``); the loop never dies of it. Frames
are decoded to linear counts by ``input_curve`` (:func:`~skyhold.vision_pi.input_curve.decode`,
``--gamma``) before the tracker; the preview shows them as captured.

``camera.read()`` runs on a capture thread (:class:`CaptureThread`), so a read that
blocks (a hung V4L2 device or picamera2 request) is a camera error after
``read_timeout_s`` instead of a frozen loop: status and heartbeat keep going while the
loop waits, the stuck thread is abandoned and the camera is re-opened with back-off.

``camera.open()`` runs on a thread of its own (:class:`OpenThread`) for the same reason:
an open still pending after ``open_timeout_s`` is a camera error. A second open is never
started while one is outstanding: each retry waits on the pending one again, adopts the
camera if it has opened meanwhile, and starts a fresh open only once it has failed. At
shutdown a pending open is abandoned, and the camera closed if it opens late.
"""

from __future__ import annotations

import logging
import math
import statistics
import threading
import time
from collections.abc import Callable
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from skyhold import sdnotify
from skyhold.schemas import keys, messages
from skyhold.vision_pi import kernels
from skyhold.vision_pi.cameras import Camera, CameraError, CapturedFrame, UnreadableFrame
from skyhold.vision_pi.detector import Detection, Reason
from skyhold.vision_pi.input_curve import LINEAR, InputCurve, decode
from skyhold.vision_pi.tracker import Tracker

log = logging.getLogger("skyhold.vision")

ROLE = keys.Role(
    service="vision",
    publishes=(keys.VISION_TARGET, keys.VISION_PREVIEW, keys.VISION_STATUS, keys.VISION_HEARTBEAT),
    subscribes=(keys.EMULATOR_TRUTH,),
)

Publish = Callable[[keys.Topic, Any], None]


def observation(
    det: Detection,
    seq: int,
    capture_ns: int,
    width: int,
    height: int,
    latency_s: float,
    area_px: float = 0.0,
) -> messages.TargetObservation:
    """The bus message of one detection."""
    found = det.found
    return messages.TargetObservation(
        stamp_ns=capture_ns,
        seq=seq,
        frame_width=max(1, width),
        frame_height=max(1, height),
        found=found,
        reason=str(det.reason),  # type: ignore[arg-type]
        u=float(det.u) if found else None,
        v=float(det.v) if found else None,
        radius_px=float(det.radius) if found else 0.0,
        blob_area_px=area_px if found else 0.0,
        latency_s=max(0.0, latency_s),
        roi=det.used_roi,
    )


def preview_jpeg(
    image: NDArray[Any], det: Detection | None, width: int = 320, quality: int = 70
) -> bytes:
    """A small JPEG of the frame (8-bit), with the detected disc drawn in red."""
    img = image
    if img.dtype != np.uint8:
        img = (img.astype(np.float32) * (255.0 / max(1.0, float(img.max())))).astype(np.uint8)
    h, w = img.shape[:2]
    scale = min(1.0, width / w)
    small = cv2.resize(
        img, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA
    )
    if small.ndim == 2:
        small = cv2.cvtColor(small, cv2.COLOR_GRAY2BGR)
    if det is not None and det.found:
        c = (round(det.u * scale), round(det.v * scale))
        cv2.circle(small, c, max(2, round(det.radius * scale)), (0, 0, 255), 1)
        cv2.drawMarker(small, c, (0, 0, 255), cv2.MARKER_CROSS, 8, 1)
    ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return bytes(buf)


def _wait_for(done: threading.Event, timeout_s: float, wait: Callable[[], None]) -> bool:
    """True once ``done`` is set, False after ``timeout_s`` s; ``wait()`` is called about
    every 0.1 s meanwhile."""
    deadline = time.monotonic() + timeout_s
    while not done.wait(min(0.1, max(0.0, deadline - time.monotonic()))):
        if time.monotonic() >= deadline:
            return False
        wait()
    return True


def _warm_up(done: threading.Event) -> None:
    """Load the compiled kernels (:func:`kernels.warm_up`), then set ``done``."""
    try:
        kernels.warm_up()
    except Exception:  # a kernel that does not compile: numpy stays (same results)
        log.exception("compiled kernels unavailable; the numpy versions stay")
    else:
        done.set()


class CaptureThread:
    """``camera.read()`` on a daemon thread, one read per request, so the caller can
    give up on a read that blocks. Abandoned after a timeout (the thread ends whenever
    the read returns); a new one serves the re-opened camera."""

    def __init__(self, camera: Camera) -> None:
        self.camera = camera
        self._request = threading.Event()
        self._done = threading.Event()
        self._result: CapturedFrame | BaseException | None = None
        self.abandoned = False
        self._thread = threading.Thread(target=self._serve, name="vision-capture", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while True:
            self._request.wait()
            self._request.clear()
            if self.abandoned:
                return
            try:
                result: CapturedFrame | BaseException = self.camera.read()
            except BaseException as exc:  # handed to the caller, raised there
                result = exc
            self._result = result
            self._done.set()

    def read(self, timeout_s: float, wait: Callable[[], None]) -> CapturedFrame:
        """One frame; ``wait()`` is called about every 0.1 s while the read is pending.
        Raises what the read raised, or :class:`CameraError` after ``timeout_s`` s."""
        self._result = None
        self._done.clear()
        self._request.set()
        if not _wait_for(self._done, timeout_s, wait):
            self.abandon()
            raise CameraError(f"camera read blocked for more than {timeout_s:g} s")
        result = self._result
        if isinstance(result, BaseException):
            raise result
        assert result is not None
        return result

    def abandon(self) -> None:
        """Let the thread end (now if idle, else when its read returns)."""
        self.abandoned = True
        self._request.set()


class OpenThread:
    """One ``camera.open()`` on a daemon thread, so the caller can stop waiting for an
    open that blocks and come back to it later."""

    def __init__(self, camera: Camera) -> None:
        self.camera = camera
        self.started = time.monotonic()
        self._done = threading.Event()
        self._lock = threading.Lock()
        self._error: BaseException | None = None
        self._abandoned = False
        threading.Thread(target=self._run, name="vision-open", daemon=True).start()

    def _run(self) -> None:
        error: BaseException | None = None
        try:
            self.camera.open()
        except BaseException as exc:  # handed to the caller, raised there
            error = exc
        with self._lock:
            self._error = error
            self._done.set()
            orphan = self._abandoned and error is None
        if orphan:
            log.info("camera %s opened after its open was abandoned: closing it", self.camera.name)
            _close_quietly(self.camera)

    def wait(self, timeout_s: float, wait: Callable[[], None]) -> bool:
        """True once the open has returned (raises what it raised), False if it is still
        pending after ``timeout_s`` s; ``wait()`` is called about every 0.1 s meanwhile."""
        if not _wait_for(self._done, timeout_s, wait):
            return False
        if self._error is not None:
            raise self._error
        return True

    def abandon(self) -> None:
        """Nobody will use the camera: close it now if it opened, or when it does."""
        with self._lock:
            self._abandoned = True
            opened = self._done.is_set() and self._error is None
        if opened:
            _close_quietly(self.camera)


def _close_quietly(camera: Camera) -> None:
    try:
        camera.close()
    except Exception:  # closing a broken camera may fail too
        log.debug("close failed", exc_info=True)


class VisionService:
    """One camera, one tracker, one publish function."""

    def __init__(
        self,
        camera: Camera,
        tracker: Tracker,
        publish: Publish,
        *,
        unit: str = keys.DEFAULT_UNIT,
        clock_ns: Callable[[], int] = time.time_ns,
        monotonic: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        preview_hz: float = 1.0,
        preview_width: int = 320,
        status_period_s: float = 1.0,
        backoff_s: float = 0.5,
        backoff_max_s: float = 8.0,
        heartbeat: Callable[[int, str, str], messages.Heartbeat] | None = None,
        read_timeout_s: float = 2.0,
        open_timeout_s: float = 5.0,
        input_curve: InputCurve = LINEAR,
    ) -> None:
        self.camera = camera
        self.tracker = tracker
        self.publish = publish
        self.unit = unit
        self.clock_ns = clock_ns
        self.monotonic = monotonic
        self.sleep = sleep
        self.preview_period = 1.0 / preview_hz if preview_hz > 0 else math.inf
        self.preview_width = preview_width
        self.status_period = status_period_s
        self.backoff_s = backoff_s
        self.backoff_max_s = backoff_max_s
        self.read_timeout_s = read_timeout_s
        self.open_timeout_s = open_timeout_s
        self.input_curve = input_curve
        self._reader: CaptureThread | None = None
        self._opener: OpenThread | None = None
        self.started = monotonic()
        self._heartbeat = heartbeat or self._default_heartbeat
        self._watchdog = sdnotify.Watchdog()
        self._open = False
        self._retry_at = 0.0
        self._delay = backoff_s
        self.last_error = ""
        self.seq = 0
        self.frames = 0
        self.drops = 0
        self._last_cam_seq: int | None = None
        self._size = (0, 0)
        self._next_preview = 0.0
        self._next_status = self.started + status_period_s
        self._status_seq = 0
        self._hb_seq = 0
        self._interval: list[tuple[bool, float | None]] = []  # found, latency (s) or None
        self._interval_start = self.started

    def _default_heartbeat(self, seq: int, state: str, detail: str) -> messages.Heartbeat:
        from skyhold import bus

        return bus.heartbeat(ROLE, self.unit, seq, self.started, state, detail)

    # ------------------------------------------------------------------ one step

    def step(self) -> messages.TargetObservation | None:
        """Process one frame (or one camera attempt); returns the published observation,
        None while waiting to retry the camera."""
        now = self.monotonic()
        try:
            if not self._open:
                if now < self._retry_at:
                    self.sleep(min(0.05, self._retry_at - now))
                    self._periodic()
                    return None
                self._open_camera()
                self._open = True
                log.info("camera %s open", self.camera.name)
            if self._reader is None:
                self._reader = CaptureThread(self.camera)
            frame = self._reader.read(self.read_timeout_s, self._periodic)
        except UnreadableFrame as exc:
            self.last_error = str(exc)
            log.warning("unreadable frame: %s", exc)
            obs = self._publish_miss(Reason.UNREADABLE, self.clock_ns())
            self._periodic()
            return obs
        except CameraError as exc:
            obs = self._camera_failed(str(exc))
            self._periodic()
            return obs
        self._delay = self.backoff_s
        obs = self._process(frame)
        self._periodic()
        return obs

    def _open_camera(self) -> None:
        """Open the camera, or wait again on an open still pending from an earlier
        attempt; :class:`CameraError` if it is still pending after ``open_timeout_s``."""
        opener = self._opener
        if opener is None:
            opener = self._opener = OpenThread(self.camera)
        else:
            log.info(
                "camera %s: open pending for %.1f s, waiting on it again",
                self.camera.name,
                time.monotonic() - opener.started,
            )
        try:
            if opener.wait(self.open_timeout_s, self._periodic):
                self._opener = None
                return
        except BaseException:
            self._opener = None  # failed: the next attempt starts a fresh open
            raise
        pending = time.monotonic() - opener.started
        again = f" (pending for {pending:.1f} s)" if pending > 1.5 * self.open_timeout_s else ""
        raise CameraError(f"camera open timed out after {self.open_timeout_s:.1f} s{again}")

    def _camera_failed(self, message: str) -> messages.TargetObservation:
        self.last_error = message
        log.error("camera %s: %s (retry in %.1f s)", self.camera.name, message, self._delay)
        if self._open:
            self._close_camera()
        self._open = False
        self._retry_at = self.monotonic() + self._delay
        self._delay = min(self.backoff_max_s, self._delay * 2.0)
        self.tracker.reset()
        return self._publish_miss(Reason.CAMERA_ERROR, self.clock_ns())

    def _close_camera(self) -> None:
        """Close the camera; after a blocked read, on a thread of its own (the close of
        a hung device may block too) and with a fresh capture thread for the re-open."""
        reader, self._reader = self._reader, None
        stuck = reader is not None and reader.abandoned
        if reader is not None:
            reader.abandon()

        if stuck:
            threading.Thread(
                target=_close_quietly, args=(self.camera,), name="vision-close", daemon=True
            ).start()
        else:
            _close_quietly(self.camera)

    def _publish_miss(self, reason: Reason, stamp_ns: int) -> messages.TargetObservation:
        det = Detection(found=False, reason=reason)
        obs = observation(det, self.seq, stamp_ns, *self._size, latency_s=0.0)
        self.seq += 1
        self.publish(keys.VISION_TARGET, obs)
        self._interval.append((False, None))
        return obs

    def _process(self, frame: CapturedFrame) -> messages.TargetObservation:
        if self._last_cam_seq is not None and frame.seq > self._last_cam_seq + 1:
            self.drops += frame.seq - self._last_cam_seq - 1
        self._last_cam_seq = frame.seq
        h, w = frame.image.shape[:2]
        self._size = (w, h)
        # decoded to linear counts (--gamma) for the tracker; the preview keeps the camera's
        det = self.tracker.process(decode(frame.image, self.input_curve))
        if not det.found and det.reason == Reason.CAMERA_ERROR:
            self.last_error = f"bad frame: {det.detail}"
        latency = (self.clock_ns() - frame.capture_ns) / 1e9
        area = math.pi * det.radius * det.radius if det.found else 0.0
        obs = observation(det, self.seq, frame.capture_ns, w, h, latency, area)
        self.seq += 1
        self.frames += 1
        self.publish(keys.VISION_TARGET, obs)
        self._interval.append((det.found, max(0.0, latency)))
        now = self.monotonic()
        if now >= self._next_preview:
            self._next_preview = now + self.preview_period
            self._publish_preview(frame, det)
        return obs

    def _publish_preview(self, frame: CapturedFrame, det: Detection) -> None:
        try:
            data = preview_jpeg(frame.image, det, self.preview_width)
        except (cv2.error, RuntimeError) as exc:
            log.warning("preview failed: %s", exc)
            return
        sec, nsec = divmod(frame.capture_ns, 1_000_000_000)
        self.publish(
            keys.VISION_PREVIEW,
            messages.CompressedImage(
                timestamp=messages.Time(sec=sec, nsec=nsec),
                frame_id="skyhold_camera",
                data=data,
                format="jpeg",
            ),
        )

    def _periodic(self) -> None:
        now = self.monotonic()
        if now < self._next_status:
            return
        self._next_status = now + self.status_period
        self._watchdog.kick()  # the loop is alive (also while the camera is in error)
        self.publish(keys.VISION_STATUS, self.status(now))
        health = {"running": ("ok", ""), "opening": ("degraded", "camera opening")}
        state, detail = health.get(self._camera_state(), ("error", self.last_error))
        self.publish(keys.VISION_HEARTBEAT, self._heartbeat(self._hb_seq, state, detail))
        self._hb_seq += 1
        self._interval = []
        self._interval_start = now

    def _camera_state(self) -> Literal["opening", "running", "camera_error"]:
        """running once open; opening while the first open is pending and nothing failed."""
        if self._open:
            return "running"
        return "camera_error" if self.last_error else "opening"

    def status(self, now: float) -> messages.VisionStatus:
        """Statistics over the interval since the last status."""
        span = max(1e-9, now - self._interval_start)
        processed = [lat for _, lat in self._interval if lat is not None]
        found = sum(1 for ok, _ in self._interval if ok)
        msg = messages.VisionStatus(
            stamp_ns=self.clock_ns(),
            seq=self._status_seq,
            camera=self.camera.name,
            state=self._camera_state(),
            width=self._size[0],
            height=self._size[1],
            fps=len(processed) / span,
            frames=self.frames,
            drops=self.drops,
            found_ratio=found / len(self._interval) if self._interval else 0.0,
            latency_s_median=statistics.median(processed) if processed else 0.0,
            last_error=self.last_error,
        )
        self._status_seq += 1
        return msg

    def run(self, stop: threading.Event, max_frames: int | None = None) -> None:
        """Step until ``stop`` is set (or ``max_frames`` observations were published).
        The detector's and the disc refine's compiled kernels are loaded (compiled, on a
        fresh install: a few s, 7 s here) on a thread meanwhile, so that the camera's
        open overlaps it; until they are, frames go through their numpy versions (a
        call to a kernel being compiled would wait for the whole compile, and the loop's
        heartbeat and watchdog with it), and the loop switches between two frames."""
        compiled = threading.Event()
        kernels.use(False)
        threading.Thread(
            target=_warm_up, args=(compiled,), name="vision-warm-up", daemon=True
        ).start()
        switched = False
        try:
            while not stop.is_set() and (max_frames is None or self.seq < max_frames):
                if not switched and compiled.is_set():
                    kernels.use(True)
                    switched = True
                    log.debug("compiled kernels in use")
                self.step()
        finally:
            kernels.use(True)  # the import-time default, for whoever runs next here
            if self._open:
                self._close_camera()
                self._open = False
            if self._opener is not None:
                self._opener.abandon()
                self._opener = None
