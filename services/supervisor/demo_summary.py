"""The demo's summary: its figures from the analysis of the recording, and its text.

The figures are :func:`skyhold.supervisor.analyze.analyse`'s, settled ones included
(:func:`~skyhold.supervisor.analyze.settled`), so ``skyhold supervisor analyze
demo.mcap --settle S`` reproduces them from the demo's recording.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


def figures(result: dict[str, Any]) -> dict[str, Any]:
    """The headline figures of an analysis result (mrad, dB, rad/s).

    ``result`` is :func:`skyhold.supervisor.analyze.analyse`'s (as ``supervisor analyze
    --json`` writes it); its ``settled`` part gives ``tracking_error_truth_settled_mrad``
    and ``jitter_settled_mrad``.
    """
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
            if "no_fix_samples" in r:  # the truth over track mode without a camera fix
                out[f"tracking_error_{src}_mrad"]["no_fix_samples"] = r["no_fix_samples"]
    bmi = result.get("bmi", {})
    if bmi.get("available"):
        out["bmi_db"] = {name: ax["bmi_db"] for name, ax in bmi["axes"].items()}
        out["bmi_amplitude_rad_s"] = {
            name: {"platform": ax["platform_amplitude"], "base": ax["base_amplitude"]}
            for name, ax in bmi["axes"].items()
        }
        out["bmi_base_axis"] = bmi["base_axis"]
    elif bmi.get("reason"):
        out["bmi_unavailable"] = bmi["reason"]
    jit = result.get("jitter", {})
    if jit.get("available"):
        out["jitter_mrad"] = {
            ax: {"max": jit[ax]["max_mrad"], "rms": jit[ax]["rms_mrad"]} for ax in ("pitch", "yaw")
        }
    settled = result.get("settled", {})
    for key, name in (("truth", "tracking_error_truth_settled_mrad"),
                      ("jitter", "jitter_settled_mrad")):  # fmt: skip
        part = settled.get(key, {})
        if part.get("available"):
            out[name] = {k: v for k, v in part.items() if k != "available"}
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
            "machine is too loaded for real time (close other programs, or allow the "
            "emulator's SCHED_FIFO: see --rt-priority)"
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


def scheduling_note(summary: dict[str, Any]) -> str:
    """How the emulator's loop was scheduled, for its line in the summary: SCHED_FIFO as
    asked, or refused (this user may not), or normal as asked ('' when unknown)."""
    asked = summary.get("rt_priority")
    policy = (summary.get("policies") or {}).get("emulator")
    if not asked or policy is None:
        return " (normal scheduling)" if asked == 0 and policy == "normal" else ""
    if policy == "fifo":
        return f" (loop SCHED_FIFO, priority {asked})"
    return (
        f" (normal scheduling: SCHED_FIFO {asked} refused, see its log; root, CAP_SYS_NICE "
        "or an rtprio limit allows it)"
    )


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
            skipped = r.get("no_fix_samples", 0)
            lines.append(
                f"tracking error, {what:<16}: rms {r['rms']:.3f} mrad, max {r['max']:.3f} mrad"
                + (f" (the camera's samples; {skipped} before a fix left out)" if skipped else "")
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
        why = fig.get("bmi_unavailable")
        lines.append(f"BMI: not available ({why})" if why else "BMI: not available")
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
            f"during the run{scheduling_note(summary)}"
        )
    if summary.get("degraded"):
        lines.append("DEGRADED (exit 1): the run completed, but")
        lines += [f"  {why}" for why in summary["degraded"]]
    if summary["errors"]:
        lines.append("errors:")
        lines += [f"  {e}" for e in summary["errors"]]
    return "\n".join(lines)


def analyse_recording(
    mcap: Path, plots_dir: Path | None, settle_s: float
) -> tuple[dict[str, Any], list[str]]:
    """Analysis result (settled figures from ``settle_s``, s) and plot files of a
    recording: what ``skyhold supervisor analyze MCAP --settle S --plots DIR`` computes."""
    from skyhold.supervisor.analyze import analyse, collect
    from skyhold.supervisor.mcap_read import TolerantReader

    reader = TolerantReader(mcap)
    run = collect(reader)
    result = analyse(run, settle_s=settle_s)
    result["damage"] = reader.damage
    plots: list[str] = []
    if plots_dir is not None:
        from skyhold.supervisor.plots import write_plots

        plots = write_plots(run, result, plots_dir)
    return result, plots
