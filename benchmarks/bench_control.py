"""Control elements of #16 on the batch twin: what each one earns, and the issue's goals.

Run: ``.venv/bin/python benchmarks/bench_control.py [--cases car,ship,still,small,moon]
[--cams skyhold,paper] [--variants paper,+fric,...] [--paper-bmi] [--robust]``.

Plant: the ``modeller`` preset (Karnopp friction, 2 us H-bridge dead time, PWM
quantisation, gyro noise, cross-axis and quantisation as they are). Every tracking run is
in TRACK at psi = -45 deg, theta = 45 deg (the paper's worst-case orientation); figures
from 2 s after the base motion starts:

* true LOS error (truth columns err_yaw / err_pitch, radial): RMS / max in mrad;
* BMI (dB) of the true platform pitch (y_p) and yaw (z_p) rates against the base y rate.

Base motions (base_motion.py): ``car`` RandomVehicle(peak=0.025 rad/s): per-axis median
|rate| 0.0051 / 0.0040 / 0.0037 rad/s (x, y, z) over its 60 s, the issue's car ("median
base rate about 0.005 rad/s"), content mostly below 1.5 Hz; ``ship`` Ship() (5 deg roll /
8 s, 2 deg pitch / 5.5 s, 0.5 deg yaw / 12 s); ``still``; ``small`` a 0.02 rad/s, 2 Hz
sine about y_b (the issue's stick-slip test); ``moon`` a still base and a target drifting
at 7.3e-5 rad/s (Earth's rotation: the tracking integral's case).
Cameras: ``skyhold``, close to skyhold's own vision (full resolution 2592x1944 with the
25 mm lens: 56 urad/px, no whole-pixel rounding, 0.05 px noise, 30 fps, 60 ms
capture-to-MCU), and ``paper`` (the preset's: 320x240 whole pixels, 15 fps, 165 ms).

Variants: ``paper`` ([paper.params] of schemas/profiles.toml), each element added alone
to it at its params.toml default (``base_ff``, off in skyhold, at gain 1), and
``skyhold`` (the params.toml defaults: every kept element).
``--paper-bmi``: the paper's four BMIs as ``skyhold sim paper`` scores them (hand-held
plant, gyro BMI). ``--robust``: skyhold on a still base with +-20 % inertia, motor
constant and friction (the 8 corners): the largest LOS error RMS (limit cycles), and the
design tool's worst margins.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import Any

from skyhold.plant_emulator import design
from skyhold.plant_emulator.base_motion import BaseMotion, RandomVehicle, Ship, Still, sine
from skyhold.plant_emulator.batch import RunConfig, run
from skyhold.plant_emulator.experiments import analyse_bmi, hand_held, true_tracking_error
from skyhold.plant_emulator.plant_params import PlantParams, load_preset
from skyhold.schemas.params import load_params
from skyhold.schemas.serial_protocol import Mode

ROOT = Path(__file__).resolve().parents[1]
PSI = math.radians(-45.0)
THETA = math.radians(45.0)
#: parameters of each element (their params.toml defaults are the skyhold values)
ELEMENTS: dict[str, tuple[str, ...]] = {
    "fric": ("fric_comp_yaw_duty", "fric_comp_pitch_duty", "fric_comp_band_rad_s"),
    "deadtime": ("deadtime_comp_duty", "deadtime_band_duty"),
    "base_ff": ("base_ff_gain",),
    "aid": ("gyro_aid", "track_yaw_kp", "track_yaw_wlag", "track_pitch_kp", "track_pitch_wlag"),
    "aid+ki": (
        "gyro_aid",
        "track_yaw_kp",
        "track_yaw_wlag",
        "track_pitch_kp",
        "track_pitch_wlag",
        "track_yaw_ki",
        "track_pitch_ki",
    ),
}


#: trial values of elements that are off in the skyhold profile (measured, not kept)
TRIAL = {"base_ff_gain": 1.0}


def paper_params() -> dict[str, float]:
    """[paper.params] of schemas/profiles.toml."""
    data = tomllib.loads((ROOT / "schemas" / "profiles.toml").read_text())
    return {k: float(v) for k, v in data["paper"]["params"].items()}


def variants() -> dict[str, dict[str, float]]:
    """Variant name -> firmware parameters over the params.toml defaults."""
    paper = paper_params()
    table = load_params()
    out = {"paper": paper}
    for name, keys in ELEMENTS.items():
        out["+" + name] = {**paper, **{k: TRIAL.get(k, table[k].default) for k in keys}}
    out["skyhold"] = {}
    return out


def skyhold_camera(p: PlantParams) -> PlantParams:
    """The plant with a camera close to skyhold's own vision (module docstring)."""
    return replace(
        p,
        cam_mode="2592x1944",
        cam_downscale=1,
        cam_focal_mm=25.0,
        cam_quantise=False,
        cam_noise_px=0.05,
        cam_fps=30.0,
        cam_latency_s=0.06,
    )


CASES: dict[str, tuple[BaseMotion, float]] = {
    "car": (RandomVehicle(peak=0.025), 12.0),
    "ship": (Ship(), 12.0),
    "still": (Still(), 6.0),
    "small": (sine("y", 0.02, 2.0), 8.0),
    "moon": (Still(), 8.0),
}
#: the Moon's apparent drift (Earth's rotation, 7.3e-5 rad/s), split over yaw and pitch
MOON_RATE = 7.27e-5 / math.sqrt(2.0)


def _moon(t: float) -> tuple[float, float]:
    return MOON_RATE * t, MOON_RATE * t


def track_case(
    plant: PlantParams,
    base: BaseMotion,
    motion_s: float,
    fw: dict[str, float],
    seed: int = 0,
    moon: bool = False,
) -> dict[str, Any]:
    """One TRACK run at psi -45, theta 45: LOS error and BMI from 2 s after motion start;
    ``moon``: the target drifts at the Moon's apparent rate (:data:`MOON_RATE`)."""
    cfg = RunConfig(
        target_motion=_moon if moon else None,
        duration_s=2.0 + motion_s,
        mode=Mode.TRACK,
        psi0=PSI,
        theta0=THETA,
        base=base,
        seed=seed,
        plant=plant,
        firmware_params=fw,
    )
    r = run(cfg)
    te = true_tracking_error(r, 2.0)  # the same figure as `sim bmi --json`'s
    assert te is not None
    out: dict[str, Any] = {"rms": te["rms_mrad"], "max": te["max_mrad"]}
    if not isinstance(base, Still):
        bmi = analyse_bmi(r, "y")["bmi"]
        out["bmi_pitch"] = bmi["pitch"]["bmi_db"]
        out["bmi_yaw"] = bmi["yaw"]["bmi_db"]
    return out


def paper_bmi(plant: PlantParams, fw: dict[str, float], seed: int = 0) -> dict[str, float]:
    """The paper's four BMIs as ``skyhold sim paper`` scores them (experiments.paper_table:
    the motions of paper_bmi_runs on the hand-held plant, 12 s, the gyros' BMI), with
    firmware ``fw``."""
    tests = {
        "aligned_pitch": (sine("y", 1.1, 2.0), "y", 0.0, 0.0, 2.0, ("pitch",)),
        "aligned_yaw": (sine("z", 1.2, 2.5), "z", 0.0, 0.0, 2.5, ("yaw",)),
        "cross": (sine("y", math.radians(28.93), 1.5), "y", PSI, THETA, 1.5, ("pitch", "yaw")),
    }
    out = {}
    for name, (base, axis, psi, theta, f, cols) in tests.items():
        cfg = RunConfig(
            duration_s=14.0,
            mode=Mode.TRACK,
            psi0=psi,
            theta0=theta,
            base=base,
            seed=seed,
            plant=hand_held(plant),
            firmware_params=fw,
        )
        res = analyse_bmi(run(cfg), axis, f)["bmi_gyro"]
        for col in cols:
            key = name if name != "cross" else f"cross_{'yp' if col == 'pitch' else 'zp'}"
            out[key] = float(res[col]["bmi_db"])
    return out


def _fmt(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default="car,ship,still,small,moon")
    ap.add_argument("--cams", default="skyhold,paper")
    ap.add_argument("--variants", default="", help="comma list (default: all)")
    ap.add_argument("--paper-bmi", action="store_true")
    ap.add_argument("--robust", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ns = ap.parse_args(argv)
    base_plant = load_preset("modeller")
    cams = {"skyhold": skyhold_camera(base_plant), "paper": base_plant}
    vs = variants()
    names = [v for v in ns.variants.split(",") if v] or list(vs)
    for n in names:
        if n not in vs:
            print(
                f"bench_control: unknown variant {n!r}; choose from {', '.join(vs)}",
                file=sys.stderr,
            )
            return 2
    run(RunConfig(duration_s=1.5))  # load the numba cache
    t0 = time.time()
    print(
        f"{'camera':<8} {'case':<6} {'variant':<10} {'LOS rms':>8} {'max':>7}"
        f" {'BMI p dB':>9} {'BMI y dB':>9}"
    )
    for cam in [c for c in ns.cams.split(",") if c]:
        for case in [c for c in ns.cases.split(",") if c]:
            base, secs = CASES[case]
            for n in names:
                r = track_case(cams[cam], base, secs, vs[n], ns.seed, case == "moon")
                print(
                    f"{cam:<8} {case:<6} {n:<10} {_fmt(r['rms']):>8} {_fmt(r['max']):>7}"
                    f" {_fmt(r.get('bmi_pitch'), 1):>9} {_fmt(r.get('bmi_yaw'), 1):>9}",
                    flush=True,
                )
    if ns.paper_bmi:
        print("\nthe paper's BMI tests (gyro BMI as sim paper scores it), dB:")
        for n in names:
            for cam in [c for c in ns.cams.split(",") if c]:
                b = paper_bmi(cams[cam], vs[n], ns.seed)
                print(
                    f"  {n:<10} {cam:<8} " + "  ".join(f"{k} {v:.1f}" for k, v in b.items()),
                    flush=True,
                )
    if ns.robust:
        print("\nrobustness, skyhold on a still base (skyhold camera), +-20 % corners:")
        worst = 0.0
        for corner in design.CORNERS:
            q = design.perturbed(cams["skyhold"], *corner)
            r = track_case(q, Still(), 6.0, {}, ns.seed)
            worst = max(worst, r["rms"])
            print(
                f"  inertia x{corner[0]} motor x{corner[1]} friction x{corner[2]}: "
                f"LOS rms {r['rms']:.4f} max {r['max']:.4f} mrad",
                flush=True,
            )
        print(f"  largest LOS rms {worst:.4f} mrad (static goal 0.05)")
        d = design.design_all(base_plant)
        rob = design.robustness(
            base_plant, (d.rate_yaw, d.rate_pitch), (d.track_yaw_aided, d.track_pitch_aided)
        )
        for k, (gm, pm) in rob.items():
            print(f"  design {k:<18} worst GM {gm:.1f} dB, PM {pm:.1f} deg (goal 6 dB, 40 deg)")
    print(f"\n({time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
