"""``skyhold demo``: the whole stack on this machine, on the emulator, then a summary.

The demo process hosts the bus (a Zenoh peer listening on a free loopback port; no
router) and starts, as child processes connected to it: the recorder (first, so it
records everything, and stopped last), the real-time emulator with a moving car's base
motion (its serial port is a free TCP port; its loop thread SCHED_FIFO where this user
may set it, ``--rt-priority``), the bridge, and the vision service on the synthetic sky.
It waits for the MCU's gyro calibration, commands STABILISE, then TRACK once vision
reports the Moon found (``--acquire-timeout`` counts from when vision reports
its camera running, so a slow camera open does not eat it), runs ``--duration`` seconds
from the STABILISE command, printing progress, and stops everything (SIGTERM, SIGKILL
after a grace period).
The recording is analysed by ``skyhold supervisor analyze``'s code (``demo_summary.py``;
``supervisor analyze OUT/demo.mcap --settle S`` gives the same figures) and the figures go
to the terminal and to ``OUT/summary.json``. The children (``demo_procs.py``) run in their
own process groups and die with the demo.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from skyhold import bus, cli_args
from skyhold.cli_args import positive_float
from skyhold.ports import free_port
from skyhold.schemas import keys
from skyhold.schemas import messages as m
from skyhold.steady_clock import steady_wall_ns
from skyhold.supervisor import commands
from skyhold.supervisor.catalog import MessageCatalog
from skyhold.supervisor.demo_procs import Child, DemoError, KernelWarmUp, say, stop_children
from skyhold.supervisor.demo_procs import install_signals as _install_signals
from skyhold.supervisor.demo_procs import wait_event as _wait
from skyhold.supervisor.demo_procs import wait_for_line as _wait_for_line
from skyhold.supervisor.demo_procs import wait_matching as _matching
from skyhold.supervisor.demo_summary import (
    SMALL_BASE_RAD_S,
    analyse_recording,
    configured_fps,
    degradation,
    figures,
    summary_text,
)
from skyhold.supervisor.roles import ROLE
from skyhold.supervisor.status import UnitStatus

__all__ = [
    "SMALL_BASE_RAD_S",
    "Watcher",
    "build_parser",
    "configured_fps",
    "degradation",
    "main",
    "progress_line",
    "run",
    "summary_text",
]

GYRO_CALIBRATING = 1 << 1  #: fault bit 1 (docs/serial-protocol.md)
RECORDING_NAME = "demo"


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
            return self.status.to_dict(steady_wall_ns())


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


#: the emulator's SCHED_FIFO priority in the demo (``--rt-priority``)
DEFAULT_RT_PRIORITY = 10


def build_parser() -> cli_args.ArgumentParser:
    p = cli_args.ArgumentParser(
        prog="skyhold demo",
        description="Run the whole stack on this machine with no hardware and no router: "
        "emulator (car base motion), bridge, vision on the synthetic sky and the recorder; "
        "acquire the Moon, track it for --duration seconds, stop everything and summarise "
        "(tracking error, BMI, jitter, messages recorded). Exit 0 if track mode was "
        "reached, every part ran and the run was not degraded (more than 10 % of the "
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
        help="emulator base motion: car (a road, ~0.005 rad/s), rough (a rough road, 0.05 rad/s "
        "peak: enough for a BMI figure), ship, none, sine:AXIS:FREQ_HZ:AMP_RAD_S (default: "
        "%(default)s)",
    )
    p.add_argument(
        "--seed", type=cli_args.integer, default=1, help="emulator noise/base-motion seed"
    )
    cli_args.add_profile_argument(
        p, "control profile the emulator's firmware runs (schemas/profiles.toml)"
    )
    p.add_argument(
        "--unit",
        default=os.environ.get("SKYHOLD_UNIT", keys.DEFAULT_UNIT),
        help="unit name (default: %(default)s; env SKYHOLD_UNIT)",
    )
    p.add_argument(
        "--vision-args",
        default="",
        metavar="'ARGS'",
        help="extra arguments for `skyhold vision`, one string",
    )
    p.add_argument(
        "--rt-priority",
        type=cli_args.rt_priority,
        default=DEFAULT_RT_PRIORITY,
        metavar="N",
        help="the emulator's loop thread runs SCHED_FIFO at priority N (1-99), as `skyhold "
        "emulator serve --rt-priority`: it stands in for the MCU's own core, and with "
        "normal scheduling on a 2-core machine 2-5 %% of its ticks were late. Needs root, "
        "CAP_SYS_NICE or an rtprio limit; without, the emulator warns in its log and runs "
        "normally, and the summary says so. 0 = normal scheduling (default: %(default)s)",
    )
    p.add_argument(
        "--progress",
        type=positive_float,
        default=3.0,
        metavar="S",
        help="progress line every S seconds (default: %(default)s)",
    )
    p.add_argument(
        "--startup-timeout",
        type=positive_float,
        default=30.0,
        metavar="S",
        help="longest wait for each part to come up (default: %(default)s)",
    )
    p.add_argument(
        "--acquire-timeout",
        type=positive_float,
        default=10.0,
        metavar="S",
        help="longest wait for vision to find the Moon, from when its camera runs "
        "(default: %(default)s)",
    )
    p.add_argument(
        "--grace",
        type=positive_float,
        default=5.0,
        metavar="S",
        help="SIGTERM -> SIGKILL grace period per stop (default: %(default)s)",
    )
    p.add_argument(
        "--settle",
        type=cli_args.non_negative_float,
        default=2.0,
        metavar="S",
        help="also score the true error from S s after entering track (default: %(default)s)",
    )
    cli_args.add_verbosity(p)
    return p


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
    bus_args = ["--connect", endpoint, "--unit", args.unit, *_verbosity(args)]
    recorder = Child(
        "recorder",
        ["supervisor", "record", "--out", str(out), "--name", RECORDING_NAME,
         "--json", str(out / "recorder-summary.json"), *bus_args],
        logs / "recorder.log",
    )  # fmt: skip
    emulator = Child(
        "emulator",
        ["emulator", "serve", "--port", "0", "--base", args.base, "--seed", str(args.seed),
         "--profile", args.profile, "--rt-priority", str(args.rt_priority),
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
    policies: dict[str, str | None] = {}  # each child's scheduling policy at the run's end
    interrupted = False
    session: bus.Bus | None = None
    try:
        say(f"demo: bus on {endpoint}, output in {out}")
        kernels = KernelWarmUp()
        kernels.start()
        session = bus.Bus.open(options, ROLE)
        # before our own subscription, which would match the probe too
        probe = session.session.declare_publisher(keys.SUPERVISOR_HEARTBEAT.key(args.unit))
        recorder.start()
        _matching(probe, args.startup_timeout, recorder)
        probe.undeclare()
        session.subscribe_raw(keys.unit_wildcard(args.unit), watcher.on_raw)
        say("demo: recorder on the bus; starting the emulator")
        emulator.start()
        line = _wait_for_line(
            emulator,
            "serving tcp ",
            args.startup_timeout,
            lambda: say(
                "demo: the emulator is still starting (its first run after an install "
                "compiles the twin's kernels, ~15 s; cached after)"
            ),
        )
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
        if not kernels.done.is_set():
            say("demo: compiling vision's kernels (the first run after an install; cached after)")
        ended = _wait(kernels.done, args.startup_timeout, [recorder, emulator, bridge], stop)
        if (not ended or kernels.error) and not stop.is_set():
            say(f"demo: vision's compiled kernels not ready ({kernels.error or 'timed out'});"
                " vision starts on its numpy versions", err=True)  # fmt: skip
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
            policies.update({c.name: c.policy() for c in everyone})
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
        "rt_priority": args.rt_priority,
        "policies": policies,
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
            result, plots = analyse_recording(mcap, out / "plots", args.settle)
        except Exception as exc:  # a broken recording must not hide the rest of the summary
            errors.append(f"analysis of {mcap} failed: {exc}")
        else:
            summary["analysis"] = result
            summary["figures"] = figures(result)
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


def _verbosity(args: argparse.Namespace) -> list[str]:
    """The children's -v/-q: the demo's own (each logs at INFO without either)."""
    return {"DEBUG": ["-v"], "WARNING": ["-q"]}.get(getattr(args, "log_level", "INFO"), [])


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``skyhold demo``; returns the exit code."""
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    cli_args.setup_logging(args)
    return run(args)


if __name__ == "__main__":
    raise SystemExit(main())
