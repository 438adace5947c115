"""`skyhold sim` flags of issue 16: --profile, --motion (car), --duration, --fw-mode and
their deprecated spellings, the true tracking error in `sim bmi --json`, `sim compare`."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from skyhold.plant_emulator import sim_cli
from tests.cli_imports import modules_loaded_by

pytestmark = pytest.mark.timeout(60)


def _bmi(tmp_path: Path, *args: str, duration: str = "3") -> dict[str, Any]:
    out = tmp_path / "bmi.json"
    assert sim_cli.main(["bmi", "--duration", duration, *args, "--json", str(out)]) == 0
    data: dict[str, Any] = json.loads(out.read_text())
    return data


def test_bmi_json_has_the_true_tracking_error_in_track_and_null_in_stabilise(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    track = _bmi(tmp_path, "--motion", "car", "--psi", "-45", "--theta", "45", duration="6")
    te = track["tracking_error"]
    assert set(te) == {"rms_mrad", "max_mrad"}
    assert math.isfinite(te["rms_mrad"]) and math.isfinite(te["max_mrad"])
    assert 0.0 < te["rms_mrad"] <= te["max_mrad"]
    assert track["profile"] == "skyhold"  # the default
    text = capsys.readouterr().out
    assert "true LOS error (from 2 s after the motion starts): RMS" in text
    stab = _bmi(tmp_path, "--fw-mode", "stabilise")
    assert stab["tracking_error"] is None
    assert "true LOS error: - (not tracking: stabilise)" in capsys.readouterr().out


def test_the_profile_changes_the_run_and_is_named(tmp_path: Path) -> None:
    """paper vs skyhold on the same seeded run: different cameras (at least), so a
    different tracking error; each result names its profile."""
    args = ("--amp", "0.05", "--psi", "-45", "--theta", "45")
    paper = _bmi(tmp_path, "--profile", "paper", *args)
    sky = _bmi(tmp_path, "--profile", "skyhold", *args)
    assert (paper["profile"], sky["profile"]) == ("paper", "skyhold")
    assert paper["tracking_error"] != sky["tracking_error"]
    step = tmp_path / "step.json"
    assert sim_cli.main(["step", "--profile", "paper", "--duration", "2", "--json", str(step)]) == 0
    assert json.loads(step.read_text())["profile"] == "paper"


def test_deprecated_spellings_still_work_and_say_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    old = tmp_path / "old.json"
    new = tmp_path / "new.json"
    base = ["bmi", "--axis", "z", "--amp", "0.5", "--freq", "2"]
    assert sim_cli.main([*base, "--seconds", "3", "--mode", "stabilise", "--json", str(old)]) == 0
    err = capsys.readouterr().err
    assert "deprecated: --seconds; use --duration" in err
    assert "deprecated: --mode; use --fw-mode" in err
    assert (
        sim_cli.main([*base, "--duration", "3", "--fw-mode", "stabilise", "--json", str(new)]) == 0
    )
    assert "deprecated" not in capsys.readouterr().err
    assert json.loads(old.read_text()) == json.loads(new.read_text())  # same run
    v = tmp_path / "vehicle.json"
    c = tmp_path / "car.json"
    assert sim_cli.main(["bmi", "--motion", "vehicle", "--duration", "6", "--json", str(v)]) == 0
    assert sim_cli.main(["bmi", "--motion", "car", "--duration", "6", "--json", str(c)]) == 0
    assert json.loads(v.read_text()) == json.loads(c.read_text())  # vehicle is car


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["bmi", "--profile", "fast"], "unknown profile 'fast'; choose one of paper, skyhold"),
        (["bmi", "--profile", "ship"], "'ship' is a base motion: use --motion ship"),
        (["step", "--profile", "x"], "unknown profile 'x'"),
        (["bmi", "--motion", "boat"], "invalid choice: 'boat'"),
        (["paper", "--profile", "skyhold"], "unrecognized arguments: --profile skyhold"),
        (["compare", "--duration", "1.5"], "scored from 2 s after the motion starts"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(args: list[str], message: str) -> None:
    res = subprocess.run(
        [sys.executable, "-m", "skyhold", "sim", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2
    assert message in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert "Traceback" not in res.stderr


def test_help_and_usage_errors_load_neither_numba_nor_python_control() -> None:
    """`skyhold sim ... --help` and a bad argument answer before the compiled plant, the
    design tool (python-control) or matplotlib load: at once, not after ~3 s of imports."""
    argvs = [["bmi", "--profile", "fast"], ["compare", "--duration", "1.5"],
             ["sweep", "--help"], ["ablation", "--help"], ["--help"]]  # fmt: skip
    heavy = ["numba", "control", "matplotlib"]
    assert modules_loaded_by("skyhold.plant_emulator.sim_cli", argvs, heavy) == []


def test_compare_quick_writes_json_and_a_plot(tmp_path: Path) -> None:
    """A real process: rows for paper, skyhold and each leave-one-out on every case,
    progress on stderr, the figure on --plots."""
    out = tmp_path / "compare.json"
    res = subprocess.run(
        [sys.executable, "-m", "skyhold", "sim", "compare", "--quick",
         "--json", str(out), "--plots", str(tmp_path / "plots")],
        capture_output=True,
        text=True,
        timeout=60,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    data = json.loads(out.read_text())
    assert data["duration_s"] == 3.0  # --quick
    rows = data["rows"]
    from skyhold.plant_emulator.compare import CASES, COLUMNS, configurations
    from skyhold.schemas.profiles import load_profile

    labels = [c for c, _ in configurations(load_profile("paper"), load_profile("skyhold"))]
    assert [(r["case"], r["config"]) for r in rows] == [(k, c) for k in CASES for c in labels]
    for r in rows:
        assert list(r) == list(COLUMNS)
        assert math.isfinite(r["rms_mrad"]) and r["rms_mrad"] <= r["max_mrad"]
        if r["case"] == "static":
            assert r["bmi_pitch_db"] is None and r["bmi_yaw_db"] is None
    assert f"[{len(rows)}/{len(rows)}]" in res.stderr
    assert (tmp_path / "plots" / "compare.png").stat().st_size > 1000
    assert "| paper " in res.stdout and "| skyhold " in res.stdout


def test_step_default_stays_in_the_cameras_view_and_a_larger_one_warns(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The paper's 150 mrad step leaves the skyhold camera's view (2592 px of 1.4 um at
    25 mm: 72.4 mrad from the boresight to the frame's side, 54.4 to its top), where the
    loop can only hold: the default is then 80 % of that half field, and it settles; a
    step given beyond it runs with a warning that says so. The paper's camera sees 150."""
    from skyhold.plant_emulator.plant_params import load_preset
    from skyhold.schemas.profiles import load_profile

    plant, skyhold, paper = load_preset(), load_profile("skyhold"), load_profile("paper")
    yaw_edge = 1e3 * math.atan((2592 - 1) / 2 * 1.4e-6 / 0.025)
    assert sim_cli.half_field_mrad(plant, skyhold, "yaw") == pytest.approx(yaw_edge, abs=0.01)
    assert sim_cli.half_field_mrad(plant, skyhold, "pitch") == pytest.approx(
        1e3 * math.atan((1944 - 1) / 2 * 1.4e-6 / 0.025), abs=0.01
    )
    assert sim_cli.half_field_mrad(plant, paper, "pitch") > 150.0
    out = tmp_path / "step.json"
    assert sim_cli.main(["step", "--duration", "2", "--json", str(out)]) == 0
    text = capsys.readouterr()
    assert f"yaw step {math.floor(0.8 * yaw_edge)} mrad:" in text.out
    assert "warning" not in text.err
    assert json.loads(out.read_text())["settling_time_s"] is not None  # it settles
    assert sim_cli.main(["step", "--duration", "2", "--size-mrad", "80"]) == 0
    text = capsys.readouterr()
    assert "takes the target out of the skyhold profile's camera view" in text.err
    assert "yaw step 80 mrad:" in text.out and "rise never" in text.out
    # a step the other way is a step too (its overshoot in mrad has the step's sign)
    neg = tmp_path / "neg.json"
    assert sim_cli.main(["step", "--duration", "2", "--size-mrad", "-20", "--json", str(neg)]) == 0
    assert "yaw step -20 mrad:" in capsys.readouterr().out
    assert json.loads(neg.read_text())["settling_time_s"] is not None
