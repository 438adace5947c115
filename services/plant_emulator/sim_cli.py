"""`skyhold sim`: batch experiments on the emulator (no bus), seeded and reproducible.

skyhold sim paper [--json OUT.json] [--short] [--seed N]   the paper's tests, side by side
skyhold sim bmi --axis y --amp 1.1 --freq 2 [--psi DEG --theta DEG] [--csv FILE]
                [--motion sine|multisine|car|ship] [--hand-held | --pivot X Y Z]
skyhold sim step --axis yaw --size-mrad 150
skyhold sim compare [--json OUT.json] [--plots DIR] [--duration S] [--quick]
                                            paper against skyhold, each element's share
skyhold sim ablation [--json OUT.json]                      each residual cause switched off
skyhold sim sensitivity [--json OUT.json]                   which metric identifies which parameter
skyhold sim sweep --axis y --amp 0.5 [--psi DEG --theta DEG] [--freqs 0.5,2,8]
                                            BMI vs frequency beside the linear model

paper, bmi, step and compare take --plots DIR: PNG figures of the runs (sim_plots.py).
bmi and step take --profile paper|skyhold (the control profile, schemas/profiles.toml;
default skyhold); paper and ablation run the paper profile.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from skyhold import cli_args
from skyhold.cli_args import finite_float, positive_float
from skyhold.plant_emulator import sim_settings as settings
from skyhold.plant_emulator.base_motion import CsvReplay, MultiSine, Ship, car, rough_road, sine
from skyhold.plant_emulator.plant_params import PRESET_HELP, PresetError, load_preset
from skyhold.schemas.profiles import DEFAULT_PROFILE, ProfileError, load_profile, load_profiles
from skyhold.schemas.serial_protocol import Mode

PAPER_PLOTS = (
    "Figures: the three BMI runs (bmi_*.png), the yaw and pitch steps (step_*.png), the "
    "measured rate- and tracking-loop frequency responses with the 38 Hz / 1 Hz design "
    "targets, and paper_summary.png: skyhold/paper per metric with its tolerance"
)
BMI_PLOTS = (
    "Figure bmi_<axis>b.png: base rate and platform LOS rates (rad/s) vs time, BMI per "
    "platform axis (paper Figs. 11-12)"
)
SWEEP_PLOTS = (
    "Figure bmi_sweep_<axis>b.png: BMI (dB) vs log frequency, pitch and yaw, at the plant "
    "step and half of it, with the linear model's curves"
)
COMPARE_PLOTS = (
    "Figure compare.png: true LOS error RMS (bars, mrad, log scale) and max (markers) per "
    "configuration on each case, the 0.25 mrad goal dashed"
)
#: base motions of ``sim bmi --motion`` (``vehicle``: the old name of ``car``)
MOTIONS = ("sine", "multisine", "car", "vehicle", "rough", "ship")
STEP_PLOTS = (
    "Figure step_<axis>.png: command, LOS angle and tracking error (mrad) vs time, settling "
    "band, overshoot and settling time marked (paper Figs. 9-10)"
)


def _add_plots(parser: argparse.ArgumentParser, what: str) -> None:
    """``--plots DIR``; ``what``: the figures it writes, for the help."""
    parser.add_argument(
        "--plots",
        type=Path,  # checked by _plot_dir_error in main, with the folder-under-a-file case
        metavar="DIR",
        help="also write PNG figures of the run(s) into DIR (created if missing; files of "
        "the same name are overwritten) and print their paths. " + what.replace("%", "%%"),
    )


def _add_duration(
    parser: argparse.ArgumentParser, default: float, what: str = "duration of the motion"
) -> None:
    """``--duration S`` and its deprecated spelling ``--seconds S`` (hidden)."""
    parser.add_argument(
        "--duration",
        type=positive_float,
        default=default,
        metavar="S",
        help=f"{what} (s, default %(default)s)",
    )
    cli_args.deprecated_alias(
        parser, "--seconds", "--duration", "duration", type=positive_float, metavar="S"
    )


def _add_fw_mode(parser: argparse.ArgumentParser) -> None:
    """``--fw-mode track|stabilise`` and its deprecated spelling ``--mode``."""
    parser.add_argument(
        "--fw-mode",
        choices=("track", "stabilise"),
        default="track",
        help="firmware mode (default %(default)s)",
    )
    cli_args.deprecated_alias(
        parser, "--mode", "--fw-mode", "fw_mode", choices=("track", "stabilise")
    )


def profile_name(text: str) -> str:
    """``--profile``: a control profile; a base-motion name (``--profile``'s old meaning
    in ``sim bmi``) gets a hint to ``--motion``."""
    if text in MOTIONS:
        raise argparse.ArgumentTypeError(
            f"{text!r} is a base motion: use --motion {text} (--profile is the control "
            f"profile: {', '.join(load_profiles())})"
        )
    return cli_args.control_profile(text)


def _add_profile(parser: argparse.ArgumentParser) -> None:
    cli_args.add_profile_argument(
        parser,
        "control profile: firmware parameters and camera (schemas/profiles.toml)",
        type=profile_name,
    )


def _parser() -> cli_args.ArgumentParser:
    ap = cli_args.ArgumentParser(
        prog="skyhold sim",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = ap.add_subparsers(dest="command", required=True)
    common = cli_args.ArgumentParser(add_help=False)
    common.add_argument("--seed", type=cli_args.integer, default=0, help="random seed (default 0)")
    common.add_argument("--preset", default="modeller", metavar="NAME|FILE", help=PRESET_HELP)
    cli_args.add_json_argument(common, "the results")
    pp = sub.add_parser(
        "paper",
        parents=[common],
        help="the paper's tests with a side-by-side table",
        description="The paper's experiments (Table I) on the batch emulator, each metric "
        "beside the paper's value and its tolerance; exit 1 if a scored row fails.",
    )
    _add_plots(pp, PAPER_PLOTS)
    pp.add_argument("--short", action="store_true", help="shorter runs (CI), same tests")
    b = sub.add_parser(
        "bmi",
        parents=[common],
        help="one base-motion isolation test (paper eq. 4)",
        description="Base-motion isolation: shake the base, print BMI (dB, median "
        "per-cycle amplitude ratio) of the pitch (y_p) and yaw (z_p) LOS rates against "
        "the disturbed base axis, and the jitter (mrad).",
    )
    _add_plots(b, BMI_PLOTS)
    b.add_argument("--axis", choices="xyz", default="y", help="disturbed base axis")
    b.add_argument("--amp", type=positive_float, default=1.1, help="sine amplitude (rad/s)")
    b.add_argument("--freq", type=positive_float, default=2.0, help="sine frequency (Hz)")
    b.add_argument(
        "--motion",
        choices=MOTIONS,
        default="sine",
        help="base motion: sine (--axis, --amp, --freq); multisine (the sine plus 1/3 "
        "amplitude at 2.3x frequency); car (random road motion on all axes, about 0.005 "
        "rad/s per axis at about 1 Hz; vehicle: an old name, now the same motion); rough "
        "(a rough road: the same random motion at a 0.05 rad/s peak per axis); ship "
        "(roll, pitch, a little yaw; periods of seconds). Default %(default)s",
    )
    _add_profile(b)
    b.add_argument(
        "--csv",
        metavar="FILE",
        help="replay a base-rate CSV instead: a header naming t or t_s and wx, wy, wz (each "
        "optionally _rad_s or _deg_s; other columns ignored), or headerless t,wx,wy,wz "
        "(s, rad/s)",
    )
    b.add_argument("--psi", type=finite_float, default=0.0, help="initial yaw gimbal angle (deg)")
    b.add_argument("--theta", type=finite_float, default=0.0, help="initial pitch angle (deg)")
    _add_duration(b, 12.0)
    _add_fw_mode(b)
    centre = b.add_mutually_exclusive_group()
    centre.add_argument(
        "--pivot",
        nargs=3,
        type=finite_float,
        metavar=("X", "Y", "Z"),
        help="the base turns about a centre away from the yaw axis: position of the yaw "
        "axis from that centre, base axes (m); default 0 0 0 (turning about the yaw axis). "
        "The base's linear acceleration then acts on the yaw assembly's mass imbalance",
    )
    centre.add_argument(
        "--hand-held",
        action="store_true",
        help="the paper's hand-applied base motion: --pivot "
        + " ".join(f"{x:g}" for x in settings.HAND_PIVOT_M)
        + " (identified from the aligned yaw BMI, docs/paper-results.md)",
    )
    s = sub.add_parser(
        "step",
        parents=[common],
        help="a tracking step response",
        description="The target jumps by --size-mrad on one axis; prints overshoot "
        "(% and mrad), rise and settling time of the tracking error.",
    )
    _add_plots(s, STEP_PLOTS)
    s.add_argument("--axis", choices=("yaw", "pitch"), default="yaw")
    s.add_argument(
        "--size-mrad",
        type=_step_size,
        default=None,
        help="step size (mrad, either sign; default: the paper's 150, or 80 %% of the "
        "camera's half field on that axis where 150 would take the target out of the "
        "profile's camera view, as with skyhold's 25 mm lens; the output line gives the "
        "size run)",
    )
    _add_duration(s, 4.0, "time after the step")
    _add_profile(s)
    sw = sub.add_parser(
        "sweep",
        parents=[common],
        help="BMI against frequency beside the linear model",
        description="Base-motion isolation against frequency: one sine run per frequency "
        "(base axis, amplitude, gimbal orientation as given), repeated at half the plant "
        "step, beside the linear model (python-control: the design tool's plant and gains, "
        "describing-function friction, the dead band's small-signal resistance). "
        "--json OUT writes {rows: [{freq_hz, amp_rad_s, bmi_pitch_db, bmi_yaw_db, "
        "bmi_pitch_db_half_step, bmi_yaw_db_half_step, linear_pitch_db, linear_yaw_db}]} "
        "(null: no measurable platform rate).",
    )
    _add_plots(sw, SWEEP_PLOTS)
    sw.add_argument("--axis", choices="xyz", default="y", help="disturbed base axis")
    sw.add_argument(
        "--amp", type=positive_float, default=0.5, help="sine amplitude (rad/s, default 0.5)"
    )
    sw.add_argument(
        "--freqs",
        type=freq_list,
        metavar="F1,F2,...",
        help="frequencies in Hz, comma-separated (default: 12 log-spaced from 0.2 to 60)",
    )
    sw.add_argument(
        "--psi", type=finite_float, default=-45.0, help="yaw gimbal angle (deg, default -45)"
    )
    sw.add_argument(
        "--theta", type=finite_float, default=45.0, help="pitch angle (deg, default 45)"
    )
    _add_fw_mode(sw)
    sw.add_argument(
        "--cycles",
        type=positive_float,
        default=settings.SWEEP_CYCLES,
        help="analysed cycles per frequency (at least %(default)s s is analysed too; "
        "default %(default)s)".replace("%(default)s s", f"{settings.SWEEP_MIN_ANALYSIS_S:g} s"),
    )
    se = sub.add_parser(
        "sensitivity",
        parents=[common],
        help="which paper metric identifies which plant parameter (+-25 %% each)",
        description="Each identified (or assumed) plant parameter is varied by -25 % and "
        "+25 %; the paper table's measured metrics are re-run and their change is given in "
        "tolerance half-widths. A parameter no metric moves by >= 0.5 is assumed, not "
        "identified.",
    )
    _add_duration(se, 8.0, "duration of each motion")
    a = sub.add_parser(
        "ablation",
        parents=[common],
        help="metrics with each residual cause switched off (paper profile)",
        description="The paper table's metrics re-run on the paper profile with each "
        "residual cause (friction, sensor noise, ...) switched off in turn, to show what "
        "each costs.",
    )
    _add_duration(a, 8.0, "duration of each motion")
    a.add_argument(
        "--cause",
        action="append",
        choices=list(settings.ABLATIONS),
        metavar="NAME",
        help="only this row (repeatable; default: every row): "
        + "; ".join(f"'{k}'" for k in settings.ABLATIONS),
    )
    c = sub.add_parser(
        "compare",
        parents=[common],
        help="paper against skyhold on the car, ship and static base, each element's share",
        description="The paper profile against skyhold, and skyhold with each of its "
        "elements (the parameters that differ from paper, a yaw/pitch pair as one, and the "
        "camera) switched back to paper, one at a time (leave-one-out), on the car, the "
        f"ship and a static base in TRACK at theta = {settings.COMPARE_THETA_DEG:g} deg, "
        f"psi = {settings.COMPARE_PSI_DEG:g} deg. Columns: true LOS error RMS / max (mrad, "
        f"from {settings.TRACK_SETTLE_S:g} s after the motion starts), BMI of the pitch "
        "(y_p/y_b) and yaw (z_p/z_b) rates (dB; - on the static base). --json OUT writes "
        "{rows: [...], duration_s, seed, preset}. Progress on stderr.",
    )
    _add_plots(c, COMPARE_PLOTS)
    c.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        metavar="S",
        help=f"seconds of base motion per case (default {settings.COMPARE_DURATION_S:g}; "
        f"{settings.COMPARE_QUICK_DURATION_S:g} with --quick)",
    )
    c.add_argument(
        "--quick",
        action="store_true",
        help=f"{settings.COMPARE_QUICK_DURATION_S:g} s per case (a smoke run: too short for the "
        "ship's BMI)",
    )
    return ap


def freq_list(text: str) -> tuple[float, ...]:
    """``--freqs``: comma-separated frequencies (Hz), each a finite number > 0."""
    parts = [x.strip() for x in text.split(",")]
    if not parts or any(not x for x in parts):
        raise argparse.ArgumentTypeError(f"{text!r}: give frequencies in Hz like 0.5,2,8")
    return tuple(positive_float(x) for x in parts)


def _s(x: float | None) -> str:
    return "never" if x is None else f"{x:.3f} s"


def _write(path: Path | None, data: Any) -> None:
    cli_args.json_output(path, data)


def _plot_dir_error(path: Path) -> str | None:
    """Create ``path`` if missing and try writing a file there; the reason if it fails."""
    if path.exists() and not path.is_dir():
        return f"{path} exists and is not a folder"
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        return f"cannot write into {path}: {exc.strerror or exc}"
    return None


def _print_plots(files: list[str]) -> None:
    print("\nplots:")
    for f in files:
        print(f"  {f}")


def _table(rows: list[dict[str, Any]], keys: list[str]) -> str:
    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.2f}"
        return "-" if v is None else str(v)

    cells = [[fmt(r[k]) for k in keys] for r in rows]
    widths = [max(len(k), *(len(c[i]) for c in cells)) for i, k in enumerate(keys)]
    lines = ["| " + " | ".join(k.ljust(w) for k, w in zip(keys, widths, strict=True)) + " |"]
    lines.append("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    lines += [
        "| " + " | ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) + " |"
        for row in cells
    ]
    return "\n".join(lines)


def _step_size(text: str) -> float:
    """``--size-mrad``: a finite step (mrad) of either sign, not 0."""
    value = finite_float(text)
    if value == 0.0:
        raise argparse.ArgumentTypeError("a step of 0 mrad has no response to measure")
    return value


#: the paper's tracking step (Figs. 9-10), mrad
PAPER_STEP_MRAD = 150.0


def half_field_mrad(plant: Any, profile: Any, axis: str) -> float:
    """The largest step (mrad) on ``axis`` (yaw or pitch) after which the profile's
    camera (the preset's, if the profile has none) still sees a target that started
    on its boresight: the angle from the boresight to the frame's edge."""
    from skyhold.plant_emulator.camera_sim import camera_for

    cam = camera_for(plant, profile.camera)
    edge_px = cam.cx if axis == "yaw" else cam.cy
    return 1e3 * math.atan(edge_px / cam.focal_px)


def _step_size_mrad(ns: argparse.Namespace, plant: Any, profile: Any) -> float:
    """``--size-mrad``, or its default: the paper's step where the camera still sees the
    target after it, else 80 % of the half field. A given step beyond the field is run
    with a warning: the camera loses the target and the loop holds (rise: never)."""
    half = half_field_mrad(plant, profile, ns.axis)
    if ns.size_mrad is None:
        return PAPER_STEP_MRAD if half > PAPER_STEP_MRAD else float(math.floor(0.8 * half))
    if abs(ns.size_mrad) >= half:
        print(
            f"skyhold sim step: warning: a {ns.size_mrad:g} mrad {ns.axis} step takes the "
            f"target out of the {ns.profile} profile's camera view ({half:.1f} mrad from its "
            "boresight to the frame's edge): the camera stops seeing it and the loop holds",
            file=sys.stderr,
        )
    return float(ns.size_mrad)


def _sweep(ns: argparse.Namespace, plant: Any, plots: Path | None) -> int:
    from skyhold.plant_emulator import sweep as sweep_mod

    mode = Mode.TRACK if ns.fw_mode == "track" else Mode.STABILISE
    rows = sweep_mod.sweep(
        ns.freqs or sweep_mod.DEFAULT_FREQS,
        ns.axis,
        ns.amp,
        math.radians(ns.psi),
        math.radians(ns.theta),
        ns.seed,
        plant,
        mode,
        cycles=ns.cycles,
    )
    dicts = [r.to_dict() for r in rows]
    print(
        f"BMI vs frequency: {ns.amp:g} rad/s about {ns.axis}_b, psi {ns.psi:g} deg, theta "
        f"{ns.theta:g} deg, {ns.fw_mode} (dB; half = half the plant step; linear = model)"
    )
    print(_table(dicts, list(dicts[0].keys())))
    _write(ns.json, {"rows": dicts})
    if plots is not None:
        title = (
            f"BMI vs frequency, {ns.amp:g} rad/s about {ns.axis}_b, "
            f"θ = {ns.theta:g}°, ψ = {ns.psi:g}° ({ns.fw_mode})"
        )
        path = plots / f"bmi_sweep_{ns.axis}b.png"
        fs = [r.freq_hz for r in rows]
        curve = sweep_mod.linear_curve(
            min(fs) / 1.2,
            max(fs) * 1.2,
            ns.axis,
            ns.amp,
            math.radians(ns.psi),
            math.radians(ns.theta),
            plant,
            mode,
        )
        _print_plots([sweep_mod.sweep_figure(rows, path, title, curve)])
    return 0


def _compare(ns: argparse.Namespace, plant: Any, plots: Path | None) -> int:
    quick, full = settings.COMPARE_QUICK_DURATION_S, settings.COMPARE_DURATION_S
    duration = ns.duration or (quick if ns.quick else full)
    if duration <= settings.TRACK_SETTLE_S:
        print(
            f"skyhold sim compare: error: --duration {duration:g} s: the error is scored from "
            f"{settings.TRACK_SETTLE_S:g} s after the motion starts; give more",
            file=sys.stderr,
        )
        return 2
    from skyhold.plant_emulator import compare as cmp

    def progress(line: str) -> None:
        print(f"skyhold sim compare: {line}", file=sys.stderr, flush=True)

    rows = cmp.compare(duration, ns.seed, plant, progress=progress)
    theta, psi = settings.COMPARE_THETA_DEG, settings.COMPARE_PSI_DEG
    print(
        f"paper against skyhold, TRACK at theta {theta:g} deg, psi {psi:g} "
        f"deg, {duration:g} s of motion per case (seed {ns.seed}); 'skyhold - X' = skyhold "
        "with element X at its paper value. Error: true LOS, mrad; BMI: dB"
    )
    shown = [
        {k: f"{v:.3f}" if k.endswith("_mrad") and v is not None else v for k, v in r.items()}
        for r in rows
    ]
    print(_table(shown, list(cmp.COLUMNS)))
    _write(ns.json, {"duration_s": duration, "seed": ns.seed, "preset": ns.preset, "rows": rows})
    if plots is not None:
        title = f"true LOS error, θ = {theta:g}°, ψ = {psi:g}°, {duration:g} s per case"
        _print_plots([cmp.compare_figure(rows, plots / "compare.png", title)])
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code (1 if a paper tolerance fails)."""
    ns = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    with cli_args.stdout_for_json(ns.json):
        return _run(ns)


def _run(ns: argparse.Namespace) -> int:
    """Run the parsed command; with ``--json -`` its text goes to stderr."""
    try:
        plant = load_preset(ns.preset)
    except PresetError as exc:
        print(f"skyhold sim: error: {exc}", file=sys.stderr)
        return 2
    try:
        profile = load_profile(getattr(ns, "profile", DEFAULT_PROFILE))
    except ProfileError as exc:  # a broken profiles.toml: the file's fault, not the user's
        print(f"skyhold sim: error: {exc}", file=sys.stderr)
        return 1
    plots: Path | None = getattr(ns, "plots", None)
    if plots is not None and (why := _plot_dir_error(plots)):
        print(f"skyhold sim {ns.command}: error: --plots: {why}", file=sys.stderr)
        return 2
    if ns.command == "sweep":
        return _sweep(ns, plant, plots)
    if ns.command == "compare":
        return _compare(ns, plant, plots)
    # the compiled plant and the design tool load only now: the parser and the checks
    # above (and compare's) answer at once
    from skyhold.plant_emulator import experiments

    traces: experiments.Traces | None = {} if plots is not None else None
    if ns.command == "paper":
        table = experiments.paper_table(ns.seed, ns.short, plant, traces=traces)
        rows = [r.to_dict() for r in table]
        print(_table(rows, ["name", "unit", "paper", "skyhold", "tolerance", "pass"]))
        n_fail = sum(1 for r in rows if r["pass"] is False)
        n_scored = sum(1 for r in rows if r["pass"] is not None)
        print(
            f"\n{n_scored - n_fail}/{n_scored} within tolerance (seed {ns.seed};"
            f" {len(rows) - n_scored} information rows, not scored: the paper's design values"
            " beside the design tool's and the twin's figures, and the yaw track overshoot,"
            " which is not independent of the step overshoot)"
        )
        _write(ns.json, {"seed": ns.seed, "short": ns.short, "preset": ns.preset, "metrics": rows})
        if plots is not None and traces is not None:
            from skyhold.plant_emulator import sim_plots

            _print_plots(sim_plots.write_paper_plots(traces, rows, plots))
        return 1 if n_fail else 0
    if ns.command == "bmi":
        if ns.csv:
            try:
                base: Any = CsvReplay.load(ns.csv)
            except OSError as exc:
                why = exc.strerror or str(exc)
                msg = f"skyhold sim bmi: error: --csv: cannot read {ns.csv}: {why}"
                print(msg, file=sys.stderr)
                return 2
            except ValueError as exc:
                print(f"skyhold sim bmi: error: --csv: {exc}", file=sys.stderr)
                return 2
            freq = None
        elif ns.motion == "sine":
            base, freq = sine(ns.axis, ns.amp, ns.freq), ns.freq
        elif ns.motion == "multisine":
            base, freq = (
                MultiSine(
                    [(ns.axis, ns.amp, ns.freq, 0.0), (ns.axis, ns.amp / 3, ns.freq * 2.3, 1.0)]
                ),
                None,
            )
        elif ns.motion in ("car", "vehicle"):
            base, freq = car(duration_s=ns.duration + 2, seed=ns.seed), None
        elif ns.motion == "rough":
            base, freq = rough_road(duration_s=ns.duration + 2, seed=ns.seed), None
        else:
            base, freq = Ship(seed=ns.seed), None
        mode = Mode.TRACK if ns.fw_mode == "track" else Mode.STABILISE
        if ns.hand_held:
            plant = experiments.hand_held(plant)
        elif ns.pivot is not None:
            if not all(math.isfinite(x) and abs(x) <= 10.0 for x in ns.pivot):
                print(
                    "skyhold sim bmi: --pivot components must be finite and within 10 m",
                    file=sys.stderr,
                )
                return 2
            plant = plant.with_(base_pivot_m=tuple(ns.pivot))
        try:
            res = experiments.bmi_run(
                base,
                ns.axis,
                math.radians(ns.psi),
                math.radians(ns.theta),
                ns.duration,
                freq,
                ns.seed,
                plant,
                mode,
                traces,
                profile,
            )
        except ValueError as exc:
            print(f"skyhold sim bmi: {exc}", file=sys.stderr)
            return 2
        res = {"profile": ns.profile, **res}
        for ax in ("pitch", "yaw"):
            bm, j = res["bmi"][ax], res["jitter"][ax]
            print(
                f"{ax:<6} BMI {bm['bmi_db']:7.2f} dB (platform {bm['platform_amplitude']:.4g}"
                f" / base {bm['base_amplitude']:.4g} rad/s, {bm['cycles']} cycles)  jitter max"
                f" {j['max_mrad']:.3f} mrad rms {j['rms_mrad']:.3f} mrad"
            )
        for ax in ("pitch", "yaw"):
            g = res["bmi_gyro"][ax]
            print(
                f"{ax:<6} BMI {g['bmi_db']:7.2f} dB from the gyros (as telemetry and "
                "`skyhold supervisor analyze` see it)"
            )
        te = res["tracking_error"]
        when = f"from {settings.TRACK_SETTLE_S:g} s after the motion starts"
        if te is None:
            print(f"true LOS error: - (not tracking: {ns.fw_mode})")
        else:
            print(
                f"true LOS error ({when}): RMS {te['rms_mrad']:.3f} mrad, max "
                f"{te['max_mrad']:.3f} mrad  (profile {ns.profile})"
            )
        _write(ns.json, res)
        if plots is not None and traces is not None:
            from skyhold.plant_emulator import sim_plots

            title = f"Base motion isolation ({ns.fw_mode}, {ns.profile} profile, " + (
                f"CSV {Path(ns.csv).name})" if ns.csv else f"{ns.motion} about {ns.axis}_b)"
            )
            _print_plots(sim_plots.write_bmi_plots(traces, plots, title))
        return 0
    if ns.command == "step":
        size_mrad = _step_size_mrad(ns, plant, profile)
        res = experiments.step_run(
            ns.axis, size_mrad * 1e-3, ns.duration, ns.seed, plant, traces, profile
        )
        res = {"profile": ns.profile, **res}
        print(
            f"{ns.axis} step {size_mrad:g} mrad: overshoot {res['overshoot_pct']:.2f} %"
            f" ({res['overshoot_mrad']:.2f} mrad), rise {_s(res['rise_time_s'])},"
            f" settling (2 %) {_s(res['settling_time_s'])}  (profile {ns.profile})"
        )
        _write(ns.json, res)
        if plots is not None and traces is not None:
            from skyhold.plant_emulator import sim_plots

            _print_plots(sim_plots.write_step_plots(traces, plots))
        return 0
    if ns.command == "sensitivity":
        from skyhold.plant_emulator import identification

        sens_rows = identification.sensitivity(ns.seed, ns.duration, plant)
        for r in sens_rows:
            who = r["identified by"] or "no metric: ASSUMED"
            conf = r["confounded with"]
            also = f" (confounded with {', '.join(conf)})" if conf else ""
            print(
                f"{r['parameter']} (preset {r['preset']}; docs: {r['claimed from']}): most "
                f"sensitive metric {who}{also}"
            )
            for k, x in r["sensitivity"].items():
                lo, mid, hi = r["low"][k], r["preset value"][k], r["high"][k]
                print(f"  {k:<18} {lo:8.2f} {mid:8.2f} {hi:8.2f}   {x:5.2f} tolerance widths")
        _write(ns.json, sens_rows)
        return 0
    rows = experiments.ablation_table(ns.seed, ns.duration, ns.cause)
    print(_table(rows, list(rows[0].keys())))
    _write(ns.json, rows)
    return 0
