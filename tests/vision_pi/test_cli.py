"""`skyhold vision detect --json` as a real subprocess on real PNG files."""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from skyhold.vision_pi.synthetic_sky import SkyScene, render
from tests.cli_imports import modules_loaded_by


def test_detect_on_a_missing_file_is_one_line_on_stderr_and_exit_1(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere.png"
    proc = subprocess.run(
        [sys.executable, "-m", "skyhold", "vision", "detect", str(missing)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [f"skyhold vision detect: {missing}: no such file"]


def test_detect_json_on_png_files_including_an_unreadable_one(tmp_path: Path) -> None:
    rng = np.random.default_rng(9)
    moon = tmp_path / "moon.png"
    cv2.imwrite(str(moon), render(SkyScene(u=123.25, v=234.75, radius=20.0), rng))
    empty = tmp_path / "empty.png"
    cv2.imwrite(str(empty), render(SkyScene(radius=0.0), rng))
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"\x89PNG truncated")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "skyhold",
            "vision",
            "detect",
            "--json",
            str(moon),
            str(broken),
            str(empty),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 1
    rows = [json.loads(line) for line in proc.stdout.splitlines()]
    assert [r["path"] for r in rows] == [str(moon), str(broken), str(empty)]
    assert rows[0]["found"] and rows[0]["reason"] == "ok"
    assert abs(rows[0]["u"] - 123.25) < 0.1 and abs(rows[0]["v"] - 234.75) < 0.1
    assert abs(rows[0]["radius"] - 20.0) < 0.5
    assert rows[1] == {
        "path": str(broken),
        "found": False,
        "u": None,
        "v": None,
        "radius": None,
        "reason": "unreadable",
    }
    assert rows[2]["found"] is False and rows[2]["reason"] == "no_candidate"
    assert "broken.png" in proc.stderr


def test_detect_all_readable_exits_zero(tmp_path: Path) -> None:
    path = tmp_path / "m.png"
    cv2.imwrite(str(path), render(SkyScene(), np.random.default_rng(1)))
    proc = subprocess.run(
        [sys.executable, "-m", "skyhold.vision_pi", "detect", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0 and "\tok\t" in proc.stdout


def test_limb_fit_choice_sets_the_detector_config() -> None:
    from skyhold.vision_pi.cli import _add_detector_arguments, _config

    p = argparse.ArgumentParser()
    _add_detector_arguments(p)
    default = _config(p.parse_args([]))
    assert default.limb_model and default.phase_bias
    model = _config(p.parse_args(["--limb-fit", "model"]))
    assert model.limb_model and not model.phase_bias
    fast = _config(p.parse_args(["--limb-fit", "fast"]))
    assert not fast.limb_model and not fast.phase_bias


def test_each_limb_fit_choice_finds_a_blurred_half_moon() -> None:
    """The three partial-Moon fits on one blurred half Moon of the independent
    renderer: each its own method name, each within the half Moon's 0.3 px."""
    from skyhold.vision_pi.cli import LIMB_FITS, _add_detector_arguments, _config
    from skyhold.vision_pi.detector import detect

    from .render import Scene
    from .render import render as render_independent

    sc = Scene.for_mode("1296x972", phase=math.radians(90.0), limb_angle=0.4, blur=1.2)
    img = render_independent(sc, np.random.default_rng(3))
    p = argparse.ArgumentParser()
    _add_detector_arguments(p)
    methods = {}
    for fit in LIMB_FITS:
        det = detect(img, _config(p.parse_args(["--limb-fit", fit])))
        assert det.found and math.hypot(det.u - sc.u, det.v - sc.v) <= 0.3, (fit, det)
        methods[fit] = det.method
    assert methods == {"phase": "limb_phase", "model": "limb_model", "fast": "limb"}


def _detector_parser() -> argparse.ArgumentParser:
    from skyhold.vision_pi.cli import _add_detector_arguments

    p = argparse.ArgumentParser(prog="test")
    _add_detector_arguments(p)
    return p


def test_radius_prior_flags_reach_the_detector_config() -> None:
    from skyhold.vision_pi.cli import _check_detector_arguments, _config

    p = _detector_parser()
    off = _config(p.parse_args([]))
    assert off.radius_prior_px is None and off.radius_prior_sigma_px == 0.2
    args = p.parse_args(["--radius-prior-px", "20.2", "--radius-prior-sigma-px", "0.1"])
    _check_detector_arguments(p, args)
    cfg = _config(args)
    assert cfg.radius_prior_px == 20.2 and cfg.radius_prior_sigma_px == 0.1
    assert _config(p.parse_args(["--radius-prior-px", "20"])).radius_prior_sigma_px == 0.2


@pytest.mark.parametrize(
    "argv,message",
    [
        (["--radius-prior-px", "0"], "'0' must be greater than 0"),
        (["--radius-prior-px", "-20"], "'-20' must be greater than 0"),
        (["--radius-prior-px", "nan"], "'nan' is not a finite number"),
        (["--radius-prior-px", "big"], "'big' is not a number"),
        (["--radius-prior-px", "20", "--radius-prior-sigma-px", "0"], "must be greater than 0"),
        (["--radius-prior-sigma-px", "0.1"], "--radius-prior-sigma-px needs --radius-prior-px"),
        (["--radius-prior-px", "20", "--limb-fit", "fast"], "acts only on a partial Moon's"),
        (["--radius-prior-px", "20", "--target", "colour"], "acts only on a partial Moon's"),
        (["--hsv-low", "35,80"], "'35,80': expected H,S,V"),
        (["--hsv-low", "35,x,80"], "'35,x,80': S is not an integer"),
        (["--hsv-low", "180,80,80"], "'180,80,80': H must be 0-179"),
        (["--hsv-high", "85,256,255"], "'85,256,255': S must be 0-255"),
        (["--hsv-high", "85,255,-1"], "'85,255,-1': V must be 0-255"),
        (["--hsv-low", "35,200,80", "--hsv-high", "85,100,255"], "--hsv-low's S (200) is above"),
        (["--hsv-low", "35,80,90", "--hsv-high", "85,255,89"], "--hsv-low's V (90) is above"),
    ],
)
def test_bad_detector_flags_are_argparse_errors(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from skyhold.vision_pi.cli import _check_detector_arguments

    p = _detector_parser()
    with pytest.raises(SystemExit) as exc:
        _check_detector_arguments(p, p.parse_args(argv))
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err, err


def test_an_hsv_range_may_wrap_through_red() -> None:
    from skyhold.vision_pi.cli import _check_detector_arguments, _config

    p = _detector_parser()
    args = p.parse_args(
        ["--target", "colour", "--hsv-low", "170,100,100", "--hsv-high", "10,255,255"]
    )
    _check_detector_arguments(p, args)
    cfg = _config(args)
    assert (cfg.hsv_low, cfg.hsv_high) == ((170, 100, 100), (10, 255, 255))
    assert _config(p.parse_args(["--hsv-high", "179,255,255"])).hsv_high == (179, 255, 255)


def test_camera_timeout_flags(capsys: pytest.CaptureFixture[str]) -> None:
    from skyhold.vision_pi.cli import run_parser

    p = run_parser()
    args = p.parse_args([])
    assert (args.open_timeout_s, args.read_timeout_s) == (5.0, 2.0)
    args = p.parse_args(["--open-timeout-s", "1.5", "--read-timeout-s", "0.5"])
    assert (args.open_timeout_s, args.read_timeout_s) == (1.5, 0.5)
    for flag in ("--open-timeout-s", "--read-timeout-s"):
        with pytest.raises(SystemExit):
            p.parse_args([flag, "0"])
        assert f"argument {flag}: '0' must be greater than 0" in capsys.readouterr().err
    assert "--open-timeout-s S" in p.format_help()


def test_detect_applies_the_radius_prior_given_on_the_command_line(tmp_path: Path) -> None:
    # a 130 deg crescent of true radius 20 px; a prior of 21 px held hard (sigma 0.01 px)
    # must show up in the reported radius, so the flag reaches the fit
    scene = SkyScene(
        u=300.4, v=200.7, radius=20.0, phase_angle=math.radians(130.0), bright_limb_angle=0.7
    )
    path = tmp_path / "crescent.png"
    cv2.imwrite(str(path), render(scene, np.random.default_rng(12)))

    def radius(*flags: str) -> float:
        proc = subprocess.run(
            [sys.executable, "-m", "skyhold", "vision", "detect", "--json", *flags, str(path)],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert proc.returncode == 0, proc.stderr
        row = json.loads(proc.stdout)
        assert row["found"], row
        return float(row["radius"])

    assert abs(radius() - 20.0) < 1.0
    assert abs(radius("--radius-prior-px", "21", "--radius-prior-sigma-px", "0.01") - 21.0) < 0.01


def test_help_and_usage_errors_load_no_detector_kernels() -> None:
    """`skyhold vision --help`, `vision detect --help` and a bad flag answer before the
    detector and its numba kernels load (on a Pi 3 that import alone takes seconds)."""
    argvs = [["--help"], ["detect", "--help"], ["--limb-fit", "nope"]]
    heavy = ["numba", "skyhold.vision_pi.detector"]
    assert modules_loaded_by("skyhold.vision_pi.cli", argvs, heavy) == []
