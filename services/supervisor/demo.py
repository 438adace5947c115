"""``skyhold demo``: the whole stack on this machine, on the emulator, then a summary.

The demo process hosts the bus (a Zenoh peer listening on a free loopback port; no
router) and starts, as child processes connected to it: the recorder (first, so it
records everything, and stopped last), the real-time emulator with a moving car's base
motion (its serial port is a free TCP port), the bridge, and the vision service on the
synthetic sky. It waits for the MCU's gyro calibration, commands STABILISE, then TRACK
once vision reports the Moon found (``--acquire-timeout`` counts from when vision reports
its camera running, so a slow camera open does not eat it), runs ``--duration`` seconds
from the STABILISE command, printing progress, and stops everything (SIGTERM, SIGKILL
after a grace period).
The recording is analysed like ``skyhold supervisor analyze`` and the figures go to the
terminal and to ``OUT/summary.json``.

Every child runs in its own process group (killed as a group), and on Linux gets
``PR_SET_PDEATHSIG`` so that even a SIGKILL of the demo takes its children with it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from skyhold import bus, cli_args
from skyhold.cli_args import positive_float
from skyhold.ports import free_port
from skyhold.schemas import keys
from skyhold.schemas import messages as m
from skyhold.schemas.profiles import DEFAULT_PROFILE, PROFILES
from skyhold.stop_signals import stop_on_signals
from skyhold.supervisor import commands
from skyhold.supervisor.catalog import MessageCatalog
from skyhold.supervisor.roles import ROLE
from skyhold.supervisor.status import UnitStatus

MRAD = 1e3
GYRO_CALIBRATING = 1 << 1  #: fault bit 1 (docs/serial-protocol.md)
RECORDING_NAME = "demo"
#: Environment variables that would re-point a child's bus; the demo gives explicit flags.
_BUS_ENV = ("SKYHOLD_CONNECT", "SKYHOLD_LISTEN", "SKYHOLD_MODE", "SKYHOLD_ZENOH_CONFIG")

#: Runs a skyhold subcommand after asking the kernel to SIGTERM it when its parent dies
#: (Linux ``prctl(PR_SET_PDEATHSIG)``; kept across exec). Exits at once if the parent is
#: already gone. Elsewhere it just runs the subcommand.
_SHIM = (
    "import os, signal, sys\n"
    "parent = int(sys.argv[1])\n"
    "if sys.platform.startswith('linux'):\n"
    "    import ctypes\n"
    "    ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)\n"
    "if os.getppid() != parent:\n"
    "    sys.exit(1)\n"
    "os.execv(sys.executable, [sys.executable, '-m', 'skyhold', *sys.argv[2:]])\n"
)


_T0 = time.monotonic()


def say(text: str, err: bool = False) -> None:
    """Print one demo line prefixed with the seconds since the demo started."""
    print(f"[{time.monotonic() - _T0:5.1f} s] {text}", file=sys.stderr if err else sys.stdout,
          flush=True)  # fmt: skip


class DemoError(RuntimeError):
    """The demo cannot go on; the message says why (with a child's log tail if relevant)."""


def log_tail(path: Path, lines: int = 15) -> str:
    """The last ``lines`` lines of a log file (or a note that it is empty)."""
    try:
        text = path.read_text(errors="replace").rstrip().splitlines()
    except OSError:
        return f"  (no log at {path})"
    if not text:
        return f"  ({path} is empty)"
    return "\n".join("  | " + line for line in text[-lines:])


@dataclass
class Child:
    """One child process: its name, command line, log file and Popen."""

    name: str
    argv: list[str]
    log_path: Path
    proc: subprocess.Popen[bytes] | None = None
    log_file: IO[bytes] | None = None
    stopped: bool = False  #: True once the demo asked it to stop

    def start(self) -> None:
        """Start in a new process group (session), stdout and stderr to the log file."""
        env = {k: v for k, v in os.environ.items() if k not in _BUS_ENV}
        env["PYTHONUNBUFFERED"] = "1"
        self.log_file = open(self.log_path, "wb")  # noqa: SIM115 - closed in close()
        cmd = [sys.executable, "-c", _SHIM, str(os.getpid()), *self.argv]
        try:
            self.proc = subprocess.Popen(
                cmd,
                stdin=subprocess.DEVNULL,
                stdout=self.log_file,
                stderr=subprocess.STDOUT,
                env=env,
                start_new_session=True,
            )
        except OSError as exc:
            raise DemoError(f"cannot start {self.name}: {exc}") from exc

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def exit_code(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def signal_group(self, sig: int) -> None:
        """Send ``sig`` to the child's whole process group (it is the group leader)."""
        if self.proc is None:
            return
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, sig)

    def failure(self, what: str) -> DemoError:
        """A :class:`DemoError` with the child's exit code and log tail."""
        code = self.exit_code()
        state = "is still running" if code is None else f"exited with code {code}"
        return DemoError(
            f"{self.name} {what} ({state}); last lines of {self.log_path}:\n"
            f"{log_tail(self.log_path)}"
        )

    def close(self) -> None:
        if self.log_file is not None:
            self.log_file.close()
            self.log_file = None


def stop_children(children: Sequence[Child], grace_s: float) -> dict[str, int | None]:
    """SIGTERM every running child's group, wait up to ``grace_s``, then SIGKILL the rest.

    Returns each child's exit code (negative: killed by that signal). Also SIGKILLs what
    is left of each group afterwards, so no grandchild survives.
    """
    for c in children:
        if c.alive():
            c.stopped = True
            c.signal_group(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    codes: dict[str, int | None] = {}
    for c in children:
        if c.proc is None:
            codes[c.name] = None
            continue
        try:
            c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            say(f"demo: {c.name} did not stop in {grace_s:g} s: SIGKILL", err=True)
            c.signal_group(signal.SIGKILL)
            c.proc.wait()
        c.signal_group(signal.SIGKILL)  # stragglers in its group, if any
        codes[c.name] = c.proc.returncode
        c.close()
    return codes


@dataclass
class Watcher:
    """Everything the demo hears on the bus: the live status plus what the phases wait for."""

    unit: str
    status: UnitStatus = field(init=False)
    lock: threading.Lock = field(default_factory=threading.Lock)
    catalog: MessageCatalog = field(default_factory=MessageCatalog)
    mcu_ready: threading.Event = field(default_factory=threading.Event)
    found: threading.Event = field(default_factory=threading.Event)
    #: vision's camera is open: a status in state running, or any processed frame
    vision_running: threading.Event = field(default_factory=threading.Event)
    link_up: threading.Event = field(default_factory=threading.Event)
    modes_seen: set[str] = field(default_factory=set)
    heard: dict[str, int] = field(default_factory=dict)  #: messages per key
    #: the MCU's (emulator's) overrun count and loop rate from its latest status
    loop_overruns: int | None = None
    loop_rate_hz: int | None = None

    def __post_init__(self) -> None:
        self.status = UnitStatus(self.unit)

    def on_raw(self, raw: bus.RawSample) -> None:
        with self.lock:
            self.heard[raw.key] = self.heard.get(raw.key, 0) + 1
        if raw.schema is None:
            return
        try:
            msg = self.catalog.decode_struct(raw.schema, raw.payload)
        except ValueError:
            return
        with self.lock:
            self.status.update(msg, raw.receive_ns)
        if isinstance(msg, m.McuStatus):
            with self.lock:
                self.loop_overruns, self.loop_rate_hz = msg.loop_overruns, msg.loop_rate_hz
            if not msg.faults & GYRO_CALIBRATING:
                self.mcu_ready.set()
        elif isinstance(msg, m.McuTelemetry):
            self.modes_seen.add(msg.mode)
        elif isinstance(msg, m.LinkStatus):
            if msg.state == "connected":
                self.link_up.set()
        elif isinstance(msg, m.VisionStatus):
            if msg.state == "running":
                self.vision_running.set()
        elif isinstance(msg, m.TargetObservation):
            if msg.reason != "camera_error":
                self.vision_running.set()
            if msg.found:
                self.found.set()

    def snapshot(self) -> dict[str, Any]:
        with self.lock:
            return self.status.to_dict(time.time_ns())


def progress_line(t_s: float, d: dict[str, Any]) -> str:
    """One progress line: time, mode, camera and true tracking error (mrad), vision fps."""
    mcu, vis = d["mcu"], d["vision"]
    te, tt = mcu["track_err_mrad"], d["truth_err_mrad"]

    def radial(e: list[float | None] | None) -> str:
        if e is None or e[0] is None or e[1] is None:  # an axis is None without a target
            return "   -  "
        return f"{math.hypot(e[0], e[1]):6.3f}"

    found = "-" if vis["found"] is None else ("found" if vis["found"] else vis["reason"])
    return (
        f"t={t_s:5.1f} s  mode {mcu['mode'] or '-':<9}  tracking error camera "
        f"{radial(te)} truth {radial(tt)} mrad  vision {vis['fps']:5.1f} fps ({found})"
    )


def _wait(
    event: threading.Event,
    timeout_s: float,
    children: Sequence[Child],
    stop: threading.Event,
) -> bool:
    """Wait for ``event``; raises if a child dies meanwhile; False on timeout or stop."""
    deadline = time.monotonic() + timeout_s
    while not event.is_set():
        if stop.is_set() or time.monotonic() >= deadline:
            return False
        for c in children:
            if not c.alive():
                raise c.failure("stopped unexpectedly")
        event.wait(0.05)
    return True


def _wait_for_line(child: Child, prefix: str, timeout_s: float) -> str:
    """The first line of the child's log starting with ``prefix`` (raises on timeout/exit)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with contextlib.suppress(OSError):
            for line in child.log_path.read_text(errors="replace").splitlines():
                if line.startswith(prefix):
                    return line
        if not child.alive():
            raise child.failure("failed to start")
        time.sleep(0.05)
    raise child.failure(f"did not print {prefix!r} within {timeout_s:g} s")


def _command(session: bus.Bus, mode: str, timeout_s: float = 3.0) -> m.CommandAck:
    """Set the MCU mode through the bridge; raises :class:`DemoError` unless accepted."""
    cmd = commands.set_mode(mode, m.now_ns())
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ack = session.query(
            keys.BRIDGE_COMMAND, cmd, timeout_s=max(0.1, deadline - time.monotonic())
        )
        if ack is not None:
            if not ack.accepted:
                raise DemoError(f"the MCU rejected {mode}: {ack.reason} ({ack.message})")
            return ack  # type: ignore[no-any-return]
        time.sleep(0.05)
    raise DemoError(f"no answer to {mode} from the bridge within {timeout_s:g} s")


def _matching(publisher: Any, timeout_s: float, child: Child) -> None:
    """Wait until the recorder's subscription reaches ``publisher`` (it is connected)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if publisher.matching_status.matching:
            return
        if not child.alive():
            raise child.failure("failed to start")
        time.sleep(0.05)
    raise child.failure(f"did not join the bus within {timeout_s:g} s")


def _figures(result: dict[str, Any]) -> dict[str, Any]:
    """The headline figures from an analysis result (mrad, dB)."""
    out: dict[str, Any] = {}
    for src, r in result.get("tracking_error", {}).items():
        if r.get("available"):
            out[f"tracking_error_{src}_mrad"] = {
                "rms": r["radial"]["rms_mrad"],
                "max": r["radial"]["max_mrad"],
                "yaw_rms": r["yaw"]["rms_mrad"],
                "pitch_rms": r["pitch"]["rms_mrad"],
                "samples": r["radial"]["samples"],
            }
    bmi = result.get("bmi", {})
    if bmi.get("available"):
        out["bmi_db"] = {name: ax["bmi_db"] for name, ax in bmi["axes"].items()}
        out["bmi_amplitude_rad_s"] = {
            name: {"platform": ax["platform_amplitude"], "base": ax["base_amplitude"]}
            for name, ax in bmi["axes"].items()
        }
        out["bmi_base_axis"] = bmi["base_axis"]
    jit = result.get("jitter", {})
    if jit.get("available"):
        out["jitter_mrad"] = {
            ax: {"max": jit[ax]["max_mrad"], "rms": jit[ax]["rms_mrad"]} for ax in ("pitch", "yaw")
        }
    return out


#: below this median base amplitude (rad/s) the summary explains why BMI is modest
SMALL_BASE_RAD_S = 0.2
#: a run is degraded when more than this share of its control ticks overran. The twin's
#: plant and firmware advance together, so a late tick is caught up; but the camera and
#: the bridge run on the wall clock, and a twin that is often more than a tick behind
#: shows them a stale world (a 60 s run with 27k overruns, 45 %, had 58 mrad jitter
#: spikes; a moderately loaded 2-core machine gives 1-2 % with no visible effect)
MAX_OVERRUN_SHARE = 0.10
#: ... or when vision delivered less than this share of its configured frame rate
MIN_VISION_SHARE = 0.5


def degradation(
    overruns: int | None,
    ticks: float,
    vision_hz: float | None,
    vision_configured_hz: float,
    drops: int,
) -> list[str]:
    """Why a run's figures are less trustworthy than they look (empty: they are not).

    ``overruns``: control ticks the emulator overran during the run (None: unknown);
    ``ticks``: control ticks in the run; ``vision_hz``: observations per second recorded
    (None: no vision summary); ``drops``: messages the recorder counted lost.
    """
    why: list[str] = []
    if overruns is not None and ticks > 0 and overruns > MAX_OVERRUN_SHARE * ticks:
        why.append(
            f"the emulator overran {overruns} of {ticks:.0f} control ticks "
            f"({100 * overruns / ticks:.1f} %, limit {100 * MAX_OVERRUN_SHARE:g} %): the "
            "machine is too loaded for real time (close other programs, or try "
            "`skyhold emulator serve --rt-priority`)"
        )
    if vision_hz is not None and vision_hz < MIN_VISION_SHARE * vision_configured_hz:
        why.append(
            f"vision ran at {vision_hz:.1f} fps, under {100 * MIN_VISION_SHARE:g} % of its "
            f"configured {vision_configured_hz:g} fps"
        )
    if drops > 0:
        why.append(f"the recorder lost {drops} messages")
    return why


def configured_fps(vision_args: str) -> float:
    """The frame rate ``--vision-args`` asks for (vision's default 30 fps otherwise)."""
    words = vision_args.split()
    for i, word in enumerate(words):
        if word == "--fps" and i + 1 < len(words):
            return float(words[i + 1])
        if word.startswith("--fps="):
            return float(word.split("=", 1)[1])
    return 30.0


def summary_text(summary: dict[str, Any]) -> str:
    """The summary for the terminal."""
    lines = ["", "=== skyhold demo summary ===", f"control profile: {summary.get('profile')}"]
    ph = summary["phases"]
    lines.append(
        f"mode reached: {summary['mode_reached']}   start-up {ph['startup_s']:.1f} s, "
        f"run {ph['run_s']:.1f} s, track from {ph.get('track_at_s', float('nan')):.1f} s, "
        f"wall {ph['wall_s']:.1f} s"
    )
    fig = summary["figures"]
    for src in ("camera", "truth"):
        r = fig.get(f"tracking_error_{src}_mrad")
        if r:
            what = "vision (camera)" if src == "camera" else "emulator truth"
            lines.append(
                f"tracking error, {what:<16}: rms {r['rms']:.3f} mrad, max {r['max']:.3f} mrad"
            )
        else:
            lines.append(f"tracking error, {src}: not available")
    settled = fig.get("tracking_error_truth_settled_mrad")
    if settled:
        lines.append(
            f"tracking error, truth after {settled['after_s']:g} s in track: rms "
            f"{settled['rms']:.3f} mrad, max {settled['max']:.3f} mrad"
        )
    if "bmi_db" in fig:
        b = fig["bmi_db"]
        amp = fig.get("bmi_amplitude_rad_s", {})
        parts = []
        for ax in ("pitch", "yaw"):
            a = amp.get(ax)
            extra = f" ({a['platform']:.3g} of {a['base']:.3g} rad/s)" if a else ""
            parts.append(f"{ax} {b[ax]:.1f} dB{extra}")
        lines.append(f"BMI (base axis {fig['bmi_base_axis']}): " + ", ".join(parts))
        if amp and max(a["base"] for a in amp.values()) < SMALL_BASE_RAD_S:
            lines.append(
                "  (small base motion: the platform keeps a friction/dead-band residual of\n"
                "   about the same size at any amplitude; the paper's BMI tests used 1.1-1.2 "
                "rad/s: `skyhold sim paper`)"
            )
    else:
        lines.append("BMI: not available")
    for key, what in (
        ("jitter_mrad", "stabilise + track, with the acquisition slew"),
        ("jitter_settled_mrad", "track from {after_s:g} s"),
    ):
        j = fig.get(key)
        if j:
            lines.append(
                f"jitter ({what.format(after_s=j.get('after_s', 0.0))}): "
                f"pitch max {j['pitch']['max']:.3f} rms {j['pitch']['rms']:.3f} mrad, "
                f"yaw max {j['yaw']['max']:.3f} rms {j['yaw']['rms']:.3f} mrad"
            )
    vis = summary.get("vision")
    if vis:
        lines.append(
            f"vision: {vis['observations']} observations, {vis['rate_hz']:.1f} fps, "
            f"found {vis['found_ratio'] * 100:.0f} %"
        )
    rec = summary["recorded"]
    lines.append(
        f"recorded {rec['messages']} messages, drops {rec['drops']}, invalid {rec['invalid']}:"
    )
    width = max((len(k) for k in rec["topics"]), default=5)
    for key, t in rec["topics"].items():
        lines.append(f"  {key:<{width}} {t['messages']:>7}  [{t['schema']}]")
    lines.append("files:")
    lines += [f"  {f}" for f in summary["files"]]
    emu = summary.get("emulator")
    if emu and emu.get("loop_overruns") is not None:
        lines.append(
            f"emulator: {emu['loop_overruns']} of {emu['ticks']:.0f} control ticks overran "
            "during the run"
        )
    if summary.get("degraded"):
        lines.append("DEGRADED (exit 1): the run completed, but")
        lines += [f"  {why}" for why in summary["degraded"]]
    if summary["errors"]:
        lines.append("errors:")
        lines += [f"  {e}" for e in summary["errors"]]
    return "\n".join(lines)


def _settled_start(run: Any, after_s: float) -> float | None:
    """Telemetry time (s) ``after_s`` after the run first entered track, or None."""
    import numpy as np

    tel = run.telemetry
    if not tel:
        return None
    in_track = tel["mode"] == 3.0  # analyze._MODE_CODE["track"]
    if not in_track.any():
        return None
    return float(tel["t"][np.argmax(in_track)]) + after_s


def _detrended_rms(t: Any, y: Any) -> float:
    """RMS of ``y`` about its least-squares line over ``t``."""
    import numpy as np

    fit = np.polyval(np.polyfit(t - t[0], y, 1), t - t[0])
    return float(np.sqrt(np.mean((y - fit) ** 2)))


def _settled_truth(run: Any, after_s: float) -> dict[str, Any] | None:
    """True LOS error over track mode from ``after_s`` after entering track (mrad): the
    radial RMS and max, and each axis's RMS about a fitted line (its fluctuation, measured
    as the jitter is)."""
    import numpy as np

    tel, tr = run.telemetry, run.truth
    start = _settled_start(run, after_s)
    if start is None or not tr:
        return None
    idx = np.clip(np.searchsorted(tel["t"], tr["t"]), 0, tel["t"].shape[0] - 1)
    sel = (tel["mode"][idx] == 3.0) & (tr["t"] >= start)
    if sel.sum() < 2:
        return None
    r = np.hypot(tr["err_yaw"][sel], tr["err_pitch"][sel]) * MRAD
    return {
        "after_s": after_s,
        "rms": float(np.sqrt(np.mean(r**2))),
        "max": float(np.max(r)),
        "yaw_detrended_rms": _detrended_rms(tr["t"][sel], tr["err_yaw"][sel]) * MRAD,
        "pitch_detrended_rms": _detrended_rms(tr["t"][sel], tr["err_pitch"][sel]) * MRAD,
        "samples": int(sel.sum()),
    }


def _settled_jitter(run: Any, after_s: float) -> dict[str, Any] | None:
    """Jitter (mrad) of the LOS integrated from the platform gyros over track mode from
    ``after_s`` after entering track: the paper's dynamic jitter, without the acquisition
    slew that the whole-run figure includes."""
    from skyhold import metrics
    from skyhold.supervisor.analyze import unique_time

    tel = run.telemetry
    start = _settled_start(run, after_s)
    if start is None:
        return None
    sel = (tel["mode"] == 3.0) & (tel["t"] >= start)
    if sel.sum() < 10:
        return None
    # on the MCU clock, as the analysis integrates rates (analyze.sample_clock)
    t, wpy, wpz = unique_time(tel["t_mcu"][sel], tel["rate_py"][sel], tel["rate_pz"][sel])
    pitch, yaw = metrics.jitter(t, wpy), metrics.jitter(t, wpz)
    return {
        "after_s": after_s,
        "pitch": {"max": pitch.max_mrad, "rms": pitch.rms_mrad},
        "yaw": {"max": yaw.max_mrad, "rms": yaw.rms_mrad},
    }


def analyse_recording(mcap: Path, plots_dir: Path) -> tuple[dict[str, Any], list[str], Any]:
    """Analysis result, plot files and run data of the demo's recording."""
    from skyhold.supervisor.analyze import analyse, collect
    from skyhold.supervisor.mcap_read import TolerantReader
    from skyhold.supervisor.plots import write_plots

    reader = TolerantReader(mcap)
    run = collect(reader)
    result = analyse(run)
    result["damage"] = reader.damage
    plots = write_plots(run, result, plots_dir)
    return result, plots, run


def build_parser() -> cli_args.ArgumentParser:
    p = cli_args.ArgumentParser(
        prog="skyhold demo",
        description="Run the whole stack on this machine with no hardware and no router: "
        "emulator (car base motion), bridge, vision on the synthetic sky and the recorder; "
        "acquire the Moon, track it for --duration seconds, stop everything and summarise "
        "(tracking error, BMI, jitter, messages recorded). Exit 0 if track mode was "
        "reached, every part ran and the run was not degraded (more than 10 %% of the "
        "emulator's control ticks overran, vision under half its frame rate, or messages "
        "lost: the summary says which), 1 otherwise, 130 on Ctrl-C.",
    )
    p.add_argument(
        "--duration",
        type=positive_float,
        default=30.0,
        metavar="S",
        help="seconds from the STABILISE command to the stop (default: %(default)s)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=Path("demo-out"),
        metavar="DIR",
        help="folder for the MCAP, plots, logs and summary.json (default: %(default)s)",
    )
    p.add_argument(
        "--base",
        default="car",
        help="emulator base motion: car, none, sine:AXIS:FREQ_HZ:AMP_RAD_S (default: %(default)s)",
    )
    p.add_argument("--seed", type=int, default=1, help="emulator noise/base-motion seed")
    p.add_argument(
        "--profile",
        choices=PROFILES,
        default=DEFAULT_PROFILE,
        help="control profile the emulator's firmware runs (schemas/profiles.toml; "
        "default: %(default)s)",
    )
    p.add_argument("--unit", default=keys.DEFAULT_UNIT, help="unit name (default: %(default)s)")
    p.add_argument(
        "--vision-args",
        default="",
        metavar="'ARGS'",
        help="extra arguments for `skyhold vision`, one string",
    )
    p.add_argument(
        "--progress",
        type=float,
        default=3.0,
        metavar="S",
        help="progress line every S seconds (default: %(default)s)",
    )
    p.add_argument(
        "--startup-timeout",
        type=float,
        default=30.0,
        metavar="S",
        help="longest wait for each part to come up (default: %(default)s)",
    )
    p.add_argument(
        "--acquire-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="longest wait for vision to find the Moon, from when its camera runs "
        "(default: %(default)s)",
    )
    p.add_argument(
        "--grace",
        type=float,
        default=5.0,
        metavar="S",
        help="SIGTERM -> SIGKILL grace period per stop (default: %(default)s)",
    )
    p.add_argument(
        "--settle",
        type=float,
        default=2.0,
        metavar="S",
        help="also score the true error from S s after entering track (default: %(default)s)",
    )
    return p


def _install_signals(stop: threading.Event) -> Callable[[], None]:
    """SIGINT/SIGTERM set ``stop``; returns a function restoring the old handlers."""
    interrupted: list[int] = []

    def announce(signum: int) -> None:
        if interrupted:  # already stopping: the grace periods bound the wait
            say("demo: still stopping the children, please wait", err=True)
            return
        interrupted.append(signum)
        say(f"demo: signal {signum}: stopping", err=True)

    return stop_on_signals(stop, announce)


def run(args: argparse.Namespace) -> int:
    """Run the demo (see the module docstring); returns the exit code."""
    t_start = time.monotonic()
    out: Path = args.out
    from skyhold.supervisor.recorder import RecorderError, check_writable

    try:
        check_writable(out)
        keys.check_unit(args.unit)
    except (RecorderError, ValueError) as exc:
        print(f"skyhold demo: {exc}", file=sys.stderr)
        return 1
    out = out.resolve()
    logs = out / "logs"
    logs.mkdir(exist_ok=True)
    mcap = out / f"{RECORDING_NAME}.mcap"
    for stale in (mcap, out / "summary.json", out / "recorder-summary.json"):
        stale.unlink(missing_ok=True)

    stop = threading.Event()
    restore = _install_signals(stop)
    watcher = Watcher(args.unit)
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    options = bus.BusOptions(listen=[endpoint], unit=args.unit)
    bus_args = ["--connect", endpoint, "--unit", args.unit]
    recorder = Child(
        "recorder",
        ["supervisor", "record", "-v", "--out", str(out), "--name", RECORDING_NAME,
         "--summary-json", str(out / "recorder-summary.json"), *bus_args],
        logs / "recorder.log",
    )  # fmt: skip
    emulator = Child(
        "emulator",
        ["emulator", "serve", "--port", "0", "--base", args.base, "--seed", str(args.seed),
         "--profile", args.profile,
         # the base profile is tabulated up front: just longer than the demo, not 300 s
         "--base-period", f"{args.duration + args.startup_timeout + 30.0:g}", *bus_args],
        logs / "emulator.log",
    )  # fmt: skip
    services: list[Child] = [emulator]
    errors: list[str] = []
    phases: dict[str, float] = {}
    mode_reached = "none"
    overruns_at_start: int | None = None
    codes: dict[str, int | None] = {}
    interrupted = False
    session: bus.Bus | None = None
    try:
        say(f"demo: bus on {endpoint}, output in {out}")
        session = bus.Bus.open(options, ROLE)
        # before our own subscription, which would match the probe too
        probe = session.session.declare_publisher(keys.SUPERVISOR_HEARTBEAT.key(args.unit))
        recorder.start()
        _matching(probe, args.startup_timeout, recorder)
        probe.undeclare()
        session.subscribe_raw(keys.unit_wildcard(args.unit), watcher.on_raw)
        say("demo: recorder on the bus; starting the emulator")
        emulator.start()
        line = _wait_for_line(emulator, "serving tcp ", args.startup_timeout)
        serial_port = int(line.rsplit(":", 1)[1])
        bridge = Child(
            "bridge",
            ["bridge", "--port", f"socket://127.0.0.1:{serial_port}", *bus_args],
            logs / "bridge.log",
        )
        vision = Child(
            "vision",
            ["vision", "--camera", "synthetic", *args.vision_args.split(), *bus_args],
            logs / "vision.log",
        )
        services += [bridge, vision]
        bridge.start()
        vision.start()
        everyone = [recorder, *services]
        say(f"demo: emulator serial on 127.0.0.1:{serial_port}; waiting for the MCU")
        if not _wait(watcher.mcu_ready, args.startup_timeout, everyone, stop) and not stop.is_set():
            raise bridge.failure(
                f"no MCU status without gyro calibration within {args.startup_timeout:g} s"
            )
        if not stop.is_set():
            phases["startup_s"] = time.monotonic() - t_start
            with watcher.lock:
                overruns_at_start = watcher.loop_overruns
            _command(session, "stabilise")
            mode_reached = "stabilise"
            t_run = time.monotonic()
            # The acquisition timer starts when vision's camera runs, not at its launch:
            # the camera's open (2 s of CPU for the old synthetic sky, under load more
            # than its 5 s open timeout) must not use up --acquire-timeout.
            if watcher.vision_running.is_set():
                say("demo: MCU ready, STABILISE; waiting for vision to find the Moon")
            else:
                say("demo: MCU ready, STABILISE; waiting for vision's camera to open")
                running = _wait(watcher.vision_running, args.startup_timeout, everyone, stop)
                if not running and not stop.is_set():
                    raise vision.failure(
                        f"reported no running camera within {args.startup_timeout:g} s"
                    )
                phases["vision_running_at_s"] = time.monotonic() - t_run
                say(
                    f"demo: vision's camera running after {phases['vision_running_at_s']:.1f} s;"
                    " waiting for it to find the Moon"
                )
            if not stop.is_set() and _wait(watcher.found, args.acquire_timeout, everyone, stop):
                _command(session, "track")
                mode_reached = "track"
                phases["track_at_s"] = time.monotonic() - t_run
                say(f"demo: Moon found, TRACK after {phases['track_at_s']:.1f} s")
            elif not stop.is_set():
                errors.append(f"vision did not find the Moon within {args.acquire_timeout:g} s")
                say(f"demo: {errors[-1]}; staying in STABILISE", err=True)
            next_progress = time.monotonic()
            end = t_run + args.duration
            while not stop.is_set() and time.monotonic() < end:
                for c in everyone:
                    if not c.alive():
                        raise c.failure("stopped unexpectedly")
                now = time.monotonic()
                if now >= next_progress:
                    say(progress_line(now - t_run, watcher.snapshot()))
                    next_progress = now + args.progress
                stop.wait(min(0.1, max(0.0, end - now)))
            phases["run_s"] = time.monotonic() - t_run
        interrupted = stop.is_set()
    except DemoError as exc:
        errors.append(str(exc))
        print(f"skyhold demo: {exc}", file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        # services first (vision, bridge, emulator), the recorder last so it records it all
        codes.update(stop_children(list(reversed(services)), args.grace))
        time.sleep(0.3)  # let the last samples reach the recorder
        codes.update(stop_children([recorder], args.grace))
        if session is not None:
            session.close()
        restore()
    for name, code in codes.items():
        if code not in (0, None):
            errors.append(f"{name} exited with code {code} (log: {logs / (name + '.log')})")
    phases.setdefault("startup_s", time.monotonic() - t_start)
    phases.setdefault("run_s", 0.0)

    summary: dict[str, Any] = {
        "unit": args.unit,
        "duration_s": args.duration,
        "base_motion": args.base,
        "profile": args.profile,
        "bus_endpoint": endpoint,
        "pids": {c.name: c.proc.pid for c in (recorder, *services) if c.proc is not None},
        "mode_reached": mode_reached,
        "modes_seen": sorted(watcher.modes_seen),
        "interrupted": interrupted,
        "exit_codes": codes,
        "errors": errors,
        "phases": phases,
        "figures": {},
        "recorded": {"messages": 0, "drops": 0, "invalid": 0, "topics": {}},
        "files": [],
    }
    rec_json = out / "recorder-summary.json"
    if rec_json.is_file():
        rec = json.loads(rec_json.read_text())
        summary["recorded"] = {k: rec[k] for k in ("messages", "drops", "invalid", "topics")}
        summary["files"] += rec["files"]
        summary["files"].append(str(rec_json))
    elif recorder.proc is not None:
        errors.append(f"the recorder wrote no summary (log: {recorder.log_path})")
    if mcap.is_file():
        try:
            result, plots, run_data = analyse_recording(mcap, out / "plots")
        except Exception as exc:  # a broken recording must not hide the rest of the summary
            errors.append(f"analysis of {mcap} failed: {exc}")
        else:
            summary["analysis"] = result
            summary["figures"] = _figures(result)
            settled = _settled_truth(run_data, args.settle)
            if settled:
                summary["figures"]["tracking_error_truth_settled_mrad"] = settled
            settled_jitter = _settled_jitter(run_data, args.settle)
            if settled_jitter:
                summary["figures"]["jitter_settled_mrad"] = settled_jitter
            if "vision" in result:
                summary["vision"] = result["vision"]
            summary["files"] += plots
    with watcher.lock:
        overruns_now, rate_hz = watcher.loop_overruns, watcher.loop_rate_hz
    overruns = (
        None if overruns_now is None or overruns_at_start is None
        else max(0, overruns_now - overruns_at_start)
    )  # fmt: skip
    ticks = phases["run_s"] * (rate_hz or 0)
    summary["emulator"] = {"loop_overruns": overruns, "ticks": ticks, "loop_rate_hz": rate_hz}
    vis_rate = summary.get("vision", {}).get("rate_hz")
    summary["degraded"] = degradation(
        overruns, ticks, vis_rate, configured_fps(args.vision_args), summary["recorded"]["drops"]
    )
    summary["files"] += [str(c.log_path) for c in (recorder, *services) if c.proc is not None]
    summary["files"].append(str(out / "summary.json"))
    phases["wall_s"] = time.monotonic() - t_start
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(summary_text(summary), flush=True)
    if interrupted:
        return 130
    return 0 if mode_reached == "track" and not errors and not summary["degraded"] else 1


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``skyhold demo``; returns the exit code."""
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    return run(args)


if __name__ == "__main__":
    raise SystemExit(main())
