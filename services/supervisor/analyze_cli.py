"""``skyhold supervisor analyze RUN.mcap``: read (tolerantly), analyse, print, write JSON/plots."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from skyhold import cli_args
from skyhold.cli_args import mcap_problem
from skyhold.supervisor.analyze import RunData, analyse, collect
from skyhold.supervisor.mcap_read import TolerantReader


class ProgressBar:
    """A one-line progress bar on stderr, redrawn at most 10 times a second."""

    def __init__(self, label: str, enabled: bool) -> None:
        self._label = label
        self._enabled = enabled
        self._last = 0.0

    def __call__(self, done: int, total: int) -> None:
        now = time.monotonic()
        if not self._enabled or (now - self._last < 0.1 and done < total):
            return
        self._last = now
        frac = done / total if total else 1.0
        bar = "#" * int(30 * frac)
        print(f"\r{self._label} [{bar:<30}] {frac * 100:5.1f} %", end="", file=sys.stderr)
        if done >= total:
            print(file=sys.stderr)


def _summary_lines(result: dict[str, object]) -> list[str]:
    lines = [f"duration {result.get('duration_s', 0.0):.1f} s"]
    bmi = result.get("bmi")
    if isinstance(bmi, dict) and bmi.get("available"):
        for name, r in bmi["axes"].items():
            tag = "aligned" if name == bmi["aligned_axis"] else "cross-coupled"
            lines.append(
                f"BMI {name:<5} {r['bmi_db']:7.1f} dB ({tag}; base {bmi['base_axis']} "
                f"{r['base_amplitude']:.3f} rad/s at {r['frequency_hz']:.2f} Hz, "
                f"{r['cycles']} cycles)"
            )
    elif isinstance(bmi, dict):
        lines.append(f"BMI: not available ({bmi.get('reason')})")
    jit = result.get("jitter")
    if isinstance(jit, dict) and jit.get("available"):
        lines.append(
            f"jitter pitch max {jit['pitch']['max_mrad']:.3f} mrad "
            f"rms {jit['pitch']['rms_mrad']:.3f}"
            f", yaw max {jit['yaw']['max_mrad']:.3f} rms {jit['yaw']['rms_mrad']:.3f} mrad"
        )
    track = result.get("tracking_error")
    if isinstance(track, dict):
        for src, r in track.items():
            if r.get("available"):
                skipped = r.get("no_fix_samples", 0)
                lines.append(
                    f"tracking error ({src}) rms {r['radial']['rms_mrad']:.3f} mrad, "
                    f"max {r['radial']['max_mrad']:.3f} mrad"
                    + (f" ({skipped} track samples before a camera fix out)" if skipped else "")
                )
    settled = result.get("settled")
    if isinstance(settled, dict):
        truth, jit = settled["truth"], settled["jitter"]
        after = f"from {settled['after_s']:g} s in track"
        if truth.get("available"):
            lines.append(
                f"tracking error (truth, {after}) rms {truth['rms']:.3f} mrad, "
                f"max {truth['max']:.3f} mrad"
            )
        if jit.get("available"):
            lines.append(
                f"jitter ({after}) pitch max {jit['pitch']['max']:.3f} mrad "
                f"rms {jit['pitch']['rms']:.3f}, yaw max {jit['yaw']['max']:.3f} "
                f"rms {jit['yaw']['rms']:.3f} mrad"
            )
    steps = result.get("steps")
    if isinstance(steps, list):
        for st in steps:
            settle = st["settling_time_s"]
            lines.append(
                f"step {st['axis']} {st['step_rad'] * 1e3:.1f} mrad at {st['t_s']:.2f} s: "
                f"overshoot {st['overshoot_pct']:.1f} % ({st['overshoot_mrad']:.2f} mrad), "
                f"settling {'-' if settle is None else f'{settle:.2f} s'}"
            )
    return lines


def nothing_to_analyse(run_data: RunData) -> str | None:
    """Why ``run_data`` holds no message the analysis reads (no telemetry, ground truth
    or target decoded), or None if it holds some."""
    if run_data.telemetry or run_data.truth or run_data.target:
        return None
    total = sum(run_data.counts.values())
    if run_data.skipped:
        return f"none of its {total} messages could be decoded ({run_data.skipped} failed)"
    if total:
        return f"its {total} messages carry no telemetry, ground truth or target"
    return "it holds no message"


def run(args: argparse.Namespace) -> int:
    """Analyse ``args.mcap``; 0 on success (also for a truncated file), 1 if unreadable,
    3 if it holds nothing to analyse (the JSON is still written, every figure
    unavailable)."""
    path: Path = args.mcap
    problem = mcap_problem(path)
    if problem is not None:
        print(f"skyhold supervisor analyze: {problem}", file=sys.stderr)
        return 1
    progress = ProgressBar(f"reading {path.name}", enabled=not args.no_progress and
                           path.stat().st_size > 5_000_000)  # fmt: skip
    reader = TolerantReader(path, progress=progress)
    run_data = collect(reader)
    result = analyse(run_data, settle_s=getattr(args, "settle", None))
    result["file"] = str(path)
    result["damage"] = reader.damage
    if reader.damage:
        print(
            f"warning: {path} is damaged or unfinished ({reader.damage}); "
            "analysed the messages before that point",
            file=sys.stderr,
        )
    try:
        if args.plots:
            from skyhold.supervisor.plots import write_plots

            result["plots"] = write_plots(run_data, result, args.plots)
        cli_args.json_output(args.json, result)
    except OSError as exc:
        print(f"skyhold supervisor analyze: cannot write {exc.filename}: {exc.strerror}",
              file=sys.stderr)  # fmt: skip
        return 1
    text = cli_args.text_stream(args.json)
    print("\n".join(_summary_lines(result)), file=text)
    if result.get("plots"):
        print("plots:", *(f"  {p}" for p in result["plots"]), sep="\n", file=text)
    empty = nothing_to_analyse(run_data)
    if empty is not None:
        print(f"skyhold supervisor analyze: nothing to analyse in {path}: {empty}",
              file=sys.stderr)  # fmt: skip
        return 3
    return 0
