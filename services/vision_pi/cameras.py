"""Camera back-ends: thin shells that deliver :class:`CapturedFrame` objects.

Chosen by one string (``--camera``)::

    synthetic               rendered Moon at the emulator's line of sight
    picamera2[:MODE]        Raspberry Pi camera (OV5647), MODE 2592x1944|1296x972|640x480
    opencv:N                OpenCV / V4L2 device number N (or a device path)
    video:PATH              a video file (loops with --loop)
    folder:DIR              the images of a folder, in name order (loops with --loop)

Every back-end raises :class:`CameraError` when it cannot deliver a frame; the service
reports it and re-opens the camera with back-off. :class:`UnreadableFrame` (a subclass)
is one bad image of a folder: reported by path, skipped.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np
from numpy.typing import NDArray

from skyhold.camera_model import CameraModel
from skyhold.vision_pi.synthetic_sky import SkyScene, background, render_on

Vec3 = tuple[float, float, float]
DEFAULT_SCENE = SkyScene()
log = logging.getLogger(__name__)
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm", ".ppm")


class CameraError(RuntimeError):
    """The camera is missing or stopped delivering frames."""


class UnreadableFrame(CameraError):
    """One image could not be read (the camera itself is fine)."""

    def __init__(self, path: str, message: str) -> None:
        super().__init__(f"{path}: {message}")
        self.path = path


@dataclass(frozen=True)
class CapturedFrame:
    """One frame: image (H, W) or (H, W, 3) BGR, capture time (ns since the Unix epoch),
    the camera's frame counter (gaps are drops) and where it came from."""

    image: NDArray[Any]
    capture_ns: int
    seq: int
    source: str = ""


class Camera(Protocol):
    """A source of frames."""

    name: str

    def open(self) -> None: ...

    def read(self) -> CapturedFrame: ...

    def close(self) -> None: ...


Clock = Callable[[], int]


class SyntheticCamera:
    """Renders the Moon where ``target()`` (a direction in platform axes, or None for
    no target) puts it through ``model``; paced at the model's frame rate with ``sleep``.

    The sky noise outside the Moon's patch comes from a pool of ``pool`` pre-rendered
    frames (fresh noise inside the patch): ~1.2 ms a frame and ~0.1 s to open at
    2592x1944, ~0.3 ms and ~10 ms at 640x480 (docs/vision.md).
    """

    def __init__(
        self,
        model: CameraModel,
        target: Callable[[], Vec3 | None],
        scene: SkyScene = DEFAULT_SCENE,
        rng: np.random.Generator | None = None,
        clock_ns: Clock = time.time_ns,
        sleep: Callable[[float], None] | None = time.sleep,
        pool: int = 2,
    ) -> None:
        self.model = model
        self.target = target
        self.scene = scene.with_camera(model)
        self.rng = rng if rng is not None else np.random.default_rng()
        self.clock_ns = clock_ns
        self.sleep = sleep
        self.pool_size = max(1, pool)
        self._pool: list[NDArray[Any]] = []
        self._seq = 0
        self._next = 0.0
        self.name = f"synthetic {model.width}x{model.height}"
        self.last_pixel: tuple[float, float] | None = None

    def open(self) -> None:
        self._pool = [background(self.scene, self.rng) for _ in range(self.pool_size)]
        self._seq = 0
        self._next = time.monotonic()

    def pixel(self, direction: Vec3 | None) -> tuple[float, float] | None:
        """Where the target direction (platform axes) falls on the image (px), or None."""
        return None if direction is None else self.model.direction_to_pixel(direction)

    def read(self) -> CapturedFrame:
        if not self._pool:
            raise CameraError("synthetic camera is not open")
        if self.sleep is not None and self.model.frame_rate_hz > 0:
            wait = self._next - time.monotonic()
            if wait > 0:
                self.sleep(wait)
            self._next = max(self._next, time.monotonic() - 1.0) + 1.0 / self.model.frame_rate_hz
        capture_ns = self.clock_ns()
        uv = self.pixel(self.target())
        self.last_pixel = uv
        base = self._pool[self._seq % self.pool_size]
        if uv is None:
            image = base.copy()
        else:
            image = render_on(base, replace(self.scene, u=uv[0], v=uv[1]), self.rng)
        frame = CapturedFrame(image, capture_ns, self._seq, self.name)
        self._seq += 1
        return frame

    def close(self) -> None:
        self._pool = []


class OpenCVCamera:
    """An OpenCV ``VideoCapture``: a V4L2 device (int or path) or a video file."""

    def __init__(
        self,
        source: int | str,
        loop: bool = False,
        clock_ns: Clock = time.time_ns,
        size: tuple[int, int] | None = None,
    ) -> None:
        self.source = source
        self.loop = loop
        self.clock_ns = clock_ns
        self.size = size
        self.name = f"opencv:{source}" if isinstance(source, int) else f"video:{source}"
        self._cap: Any = None
        self._seq = 0
        self._is_file = isinstance(source, str) and Path(source).is_file()

    def open(self) -> None:
        if (
            isinstance(self.source, str)
            and not self.source.startswith("/dev/")
            and not Path(self.source).exists()
        ):
            raise CameraError(f"{self.source}: no such file")
        cap = cv2.VideoCapture(self.source)
        if not cap.isOpened():
            raise CameraError(f"cannot open {self.name}")
        if self.size is not None:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.size[0])
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.size[1])
        self._cap = cap

    def read(self) -> CapturedFrame:
        if self._cap is None:
            raise CameraError(f"{self.name} is not open")
        ok, image = self._cap.read()
        if not ok and self._is_file and self.loop:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, image = self._cap.read()
        if not ok or image is None:
            raise CameraError(
                f"{self.name} delivered no frame" + (" (end of video)" if self._is_file else "")
            )
        frame = CapturedFrame(image, self.clock_ns(), self._seq, self.name)
        self._seq += 1
        return frame

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None


class FolderCamera:
    """The images of a folder in name order, one per read; loops if ``loop``."""

    def __init__(self, folder: str, loop: bool = False, clock_ns: Clock = time.time_ns) -> None:
        self.folder = Path(folder)
        self.loop = loop
        self.clock_ns = clock_ns
        self.name = f"folder:{folder}"
        self._files: list[Path] = []
        self._index = 0
        self._seq = 0

    def open(self) -> None:
        if not self.folder.is_dir():
            raise CameraError(f"{self.folder}: not a folder")
        self._files = sorted(p for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self._files:
            raise CameraError(f"{self.folder}: no images ({', '.join(IMAGE_SUFFIXES)})")
        self._index = 0

    def read(self) -> CapturedFrame:
        if not self._files:
            raise CameraError(f"{self.name} is not open")
        if self._index >= len(self._files):
            if not self.loop:
                raise CameraError(f"{self.name}: no more images")
            self._index = 0
        path = self._files[self._index]
        self._index += 1
        seq = self._seq
        self._seq += 1
        image = read_image(path)
        return CapturedFrame(image, self.clock_ns(), seq, str(path))

    def close(self) -> None:
        self._files = []


def read_image(path: str | Path) -> NDArray[Any]:
    """Read an image file as gray or BGR (8 or 16 bit); :class:`UnreadableFrame` if not."""
    if not Path(path).exists():  # before OpenCV, which warns on stderr of its own
        raise UnreadableFrame(str(path), "no such file")
    try:
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise UnreadableFrame(str(path), str(exc)) from None
    if image is None:
        raise UnreadableFrame(str(path), "not a readable image")
    if image.dtype not in (np.uint8, np.uint16):
        raise UnreadableFrame(str(path), f"unsupported pixel type {image.dtype}")
    return np.asarray(image)


#: the Pi ISP's tone curve for a linear response: (input, output) pairs, 16-bit
LINEAR_GAMMA_CURVE = [0, 0, 65535, 65535]


def linear_tuning(tuning: dict[str, Any]) -> list[str]:
    """Make a libcamera Raspberry Pi tuning (a parsed tuning JSON, version 2: a list
    of ``{"rpi.<algorithm>": {...}}`` under ``"algorithms"``) give a linear response,
    in place: the contrast algorithm's gamma curve an identity and its adaptive
    contrast enhancement off. The detector's limb models assume pixel values
    proportional to the light (sRGB-like encoding moves a half Moon's centre 0.05-0.09
    px and a crescent's 0.2-0.36 px, docs/vision.md). Returns what was changed (empty
    if the tuning has no contrast algorithm: the ISP then applies no curve)."""
    changed: list[str] = []
    for algo in tuning.get("algorithms", []):
        contrast = algo.get("rpi.contrast") if isinstance(algo, dict) else None
        if isinstance(contrast, dict):
            contrast["ce_enable"] = 0
            contrast["gamma_curve"] = list(LINEAR_GAMMA_CURVE)
            changed.append("rpi.contrast: identity gamma curve, no contrast enhancement")
    return changed


class Picamera2Camera:
    """The Raspberry Pi camera through picamera2 (only on a Pi). Frames are BGR
    (picamera2's "RGB888" is B, G, R in memory); capture time from the sensor time
    stamp (CLOCK_BOOTTIME ns) mapped to the Unix epoch.

    The ISP is asked for a linear response (:func:`linear_tuning` on the sensor's own
    tuning file) and no sharpening (the ``Sharpness`` control 0): its default tone curve
    and sharpening change the limb's profile that the detector measures (with both, an
    independent renderer's half Moon at 640x480 was 0.19 px off against 0.07 px
    linear). Where the tuning file cannot be loaded the default one is used, with a
    warning in the log."""

    def __init__(
        self, mode: str = "2592x1944", frame_rate_hz: float = 30.0, exposure_s: float | None = None
    ) -> None:
        width, height = (int(x) for x in mode.split("x"))
        self.size = (width, height)
        self.frame_rate_hz = frame_rate_hz
        self.exposure_s = exposure_s
        self.name = f"picamera2:{mode}"
        self._cam: Any = None

    def open(self) -> None:
        try:
            from picamera2 import Picamera2
        except ImportError as exc:
            raise CameraError(
                f"picamera2 is not installed (only on a Raspberry Pi): {exc}"
            ) from None
        try:
            cam = Picamera2(tuning=self._linear_tuning(Picamera2))
            controls: dict[str, Any] = {"FrameRate": self.frame_rate_hz, "Sharpness": 0.0}
            if self.exposure_s is not None:
                controls.update(AeEnable=False, ExposureTime=int(self.exposure_s * 1e6))
            config = cam.create_video_configuration(
                main={"size": self.size, "format": "RGB888"}, controls=controls, buffer_count=4
            )
            cam.configure(config)
            cam.start()
        except Exception as exc:  # the library raises many types
            raise CameraError(f"cannot start the Pi camera: {exc}") from None
        self._cam = cam

    def _linear_tuning(self, picamera2: Any) -> dict[str, Any] | None:
        """The sensor's tuning made linear, or None (the default tuning) if it cannot
        be read."""
        try:
            model = str(picamera2.global_camera_info()[0]["Model"])
            tuning: dict[str, Any] = picamera2.load_tuning_file(f"{model}.json")
        except Exception as exc:  # no camera listed, no file, bad JSON: many types
            log.warning("Pi camera: default ISP tuning (gamma-encoded frames): %s", exc)
            return None
        changed = linear_tuning(tuning)
        log.info("Pi camera: %s tuning, %s", model, "; ".join(changed) or "no tone curve")
        return tuning

    def read(self) -> CapturedFrame:
        if self._cam is None:
            raise CameraError("Pi camera is not open")
        try:
            request = self._cam.capture_request()
            try:
                image = request.make_array("main")
                meta = request.get_metadata()
            finally:
                request.release()
        except Exception as exc:
            raise CameraError(f"Pi camera stopped: {exc}") from None
        sensor_ns = int(meta.get("SensorTimestamp", 0))
        if sensor_ns > 0:
            capture_ns = sensor_ns + (time.time_ns() - time.clock_gettime_ns(time.CLOCK_BOOTTIME))
        else:
            capture_ns = time.time_ns()
        seq = int(meta.get("FrameSequence", -1))
        return CapturedFrame(np.ascontiguousarray(image), capture_ns, seq, self.name)

    def close(self) -> None:
        if self._cam is not None:
            try:
                self._cam.stop()
                self._cam.close()
            finally:
                self._cam = None


def open_camera_spec(
    spec: str,
    *,
    model: CameraModel,
    target: Callable[[], Vec3 | None] = lambda: None,
    scene: SkyScene = DEFAULT_SCENE,
    loop: bool = False,
    rng: np.random.Generator | None = None,
) -> Camera:
    """The (not yet opened) camera for a ``--camera`` string; ValueError if malformed."""
    kind, _, arg = spec.partition(":")
    if kind == "synthetic":
        return SyntheticCamera(model, target, scene, rng)
    if kind == "picamera2":
        mode = arg or f"{model.width}x{model.height}"
        return Picamera2Camera(mode, model.frame_rate_hz)
    if kind == "opencv":
        src: int | str = int(arg) if arg.isdigit() else arg
        if src == "":
            raise ValueError("opencv needs a device: opencv:0 or opencv:/dev/video0")
        return OpenCVCamera(src, size=(model.width, model.height))
    if kind == "video" and arg:
        return OpenCVCamera(arg, loop=loop)
    if kind == "folder" and arg:
        return FolderCamera(arg, loop=loop)
    raise ValueError(
        f"unknown camera {spec!r}: use synthetic, picamera2[:MODE], opencv:N, video:PATH "
        "or folder:DIR"
    )


def yaw_pitch_direction(yaw: float, pitch: float) -> Vec3:
    """Unit direction in platform axes of a target at tracking errors (yaw, pitch) rad."""
    return (math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), -math.sin(pitch))
