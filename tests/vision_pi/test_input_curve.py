"""The input curve (``--gamma``): its look-up tables, its effect on sRGB-encoded Moons
of the independent renderer, and the flag on ``skyhold vision detect``."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from skyhold.vision_pi.detector import DetectorConfig
from skyhold.vision_pi.frame import saturation_level, to_gray
from skyhold.vision_pi.input_curve import (
    DECODED_BITS,
    LINEAR,
    SRGB,
    InputCurve,
    decode,
    lut,
    parse_curve,
    srgb_to_linear,
)

from .indep import BASE, PHASES, measure, seed_of
from .render_indep import render


def test_srgb_inverse_at_known_points() -> None:
    # IEC 61966-2-1: the two branches meet at 0.04045 -> 0.0031308; 0.5 -> 0.21404;
    # 8-bit code 128 -> 0.21586
    x = np.array([0.0, 0.04045, 0.5, 128 / 255, 1.0])
    np.testing.assert_allclose(
        srgb_to_linear(x), [0.0, 0.0031308, 0.21404, 0.21586, 1.0], atol=2e-6
    )
    assert srgb_to_linear(np.array([0.02]))[0] == pytest.approx(0.02 / 12.92)


@pytest.mark.parametrize("curve", [SRGB, InputCurve("power", 2.2), InputCurve("power", 1.8)])
def test_8_bit_tables_run_0_to_1023_monotonic(curve: InputCurve) -> None:
    table = lut(curve)
    assert table.dtype == np.uint16 and table.shape == (256,)
    assert table[0] == 0 and table[255] == 2**DECODED_BITS - 1 == 1023
    assert np.all(np.diff(table.astype(np.int32)) >= 0)


def test_table_values() -> None:
    srgb = lut(SRGB)
    assert srgb[128] == round(0.2158605 * 1023) == 221
    assert srgb[10] == round(10 / 255 / 12.92 * 1023) == 3  # the linear branch
    assert lut(InputCurve("power", 2.2))[128] == round((128 / 255) ** 2.2 * 1023) == 225
    wide = lut(SRGB, 16)
    assert wide.shape == (65536,) and wide[0] == 0 and wide[65535] == 65535
    assert abs(int(wide[32768]) - 0.21404 * 65535) < 2
    assert np.all(np.diff(wide.astype(np.int32)) >= 0)


def test_a_decoded_255_is_the_detectors_saturated_level() -> None:
    assert DetectorConfig().bit_depth == DECODED_BITS
    frame = np.full((16, 16), 40, np.uint8)
    frame[4:8, 4:8] = 255
    gray = to_gray(decode(frame, SRGB))
    assert gray.dtype == np.uint16 and int(gray.max()) == 1023
    assert saturation_level(gray, DetectorConfig()) == 1023.0
    # no saturated pixel: the level is still the 10-bit one
    assert saturation_level(to_gray(decode(frame // 2, SRGB)), DetectorConfig()) == 1023.0


def test_colour_is_decoded_per_channel_and_linear_is_the_frame_itself() -> None:
    rng = np.random.default_rng(4)
    bgr = rng.integers(0, 256, (12, 10, 3), dtype=np.uint8)
    out = decode(bgr, SRGB)
    assert out.shape == bgr.shape and out.dtype == np.uint16
    for c in range(3):
        np.testing.assert_array_equal(out[:, :, c], lut(SRGB)[bgr[:, :, c]])
    assert decode(bgr, LINEAR) is bgr
    assert decode(bgr, InputCurve("power", 1.0)) is bgr
    wide = rng.integers(0, 65536, (9, 9), dtype=np.uint16)
    np.testing.assert_array_equal(decode(wide, SRGB), lut(SRGB, 16)[wide])


@pytest.mark.parametrize(
    "text,curve",
    [("linear", LINEAR), ("srgb", SRGB), ("SRGB", SRGB), ("2.2", InputCurve("power", 2.2))],
)
def test_parse_curve(text: str, curve: InputCurve) -> None:
    assert parse_curve(text) == curve
    assert str(parse_curve(text)) == text.lower()


@pytest.mark.parametrize("text", ["0", "-2.2", "nan", "inf", "gamma", ""])
def test_parse_curve_refuses(text: str) -> None:
    with pytest.raises(ValueError):
        parse_curve(text)


def test_a_decoded_srgb_crescent_is_measured_as_a_linear_one() -> None:
    """The independent renderer's sRGB-encoded 130 deg crescents at 2592x1944, gray and
    BGR, the scenes of ``python -m tests.vision_pi.indep --gamma``: measured as linear, the
    centre is pulled 0.27-0.41 px towards the bright limb (radius +0.02..+0.23 px);
    decoded by the ``--gamma srgb`` function, 0.004-0.041 px off, along -0.024..+0.039
    (session measure, 3 frames each)."""
    mode = "2592x1944"
    for colour in (False, True):
        sw = replace(BASE, gamma=True, colour=colour)
        for i in range(3):
            frame, truth = render(
                mode, PHASES["crescent"], sw, seed_of("gamma", mode, "crescent", i)
            )
            encoded = measure(frame, truth)
            decoded = measure(decode(frame, SRGB), truth)
            assert encoded.along > 0.2, (colour, i, encoded)
            assert decoded.err < 0.1 and abs(decoded.along) < 0.1, (colour, i, decoded)


def _detect(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "skyhold", "vision", "detect", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_detect_gamma_srgb_on_a_png(tmp_path: Path) -> None:
    mode = "1296x972"
    frame, truth = render(
        mode, PHASES["half"], replace(BASE, gamma=True), seed_of("gamma", mode, "half", 0)
    )
    path = tmp_path / "half.png"
    assert cv2.imwrite(str(path), frame)
    rows = {}
    for gamma in ("linear", "srgb"):
        proc = _detect("--json", "--gamma", gamma, str(path))
        assert proc.returncode == 0, proc.stderr
        row = json.loads(proc.stdout)
        assert row["found"] and row["reason"] == "ok", row
        rows[gamma] = math.hypot(row["u"] - truth.u, row["v"] - truth.v)
    decoded = measure(decode(frame, SRGB), truth)
    assert rows["srgb"] == pytest.approx(decoded.err, abs=1e-9)  # the same function
    # measured: 0.097 px taken as linear (along the Sun +0.097), 0.006 px decoded
    assert rows["linear"] > 0.05 and rows["srgb"] < 0.03


@pytest.mark.parametrize(
    "value,message",
    [
        ("0", "'0': a power must be a finite number greater than 0"),
        ("nan", "'nan': a power must be a finite number greater than 0"),
        ("sRGB2", "'sRGB2': expected linear, srgb or a power such as 2.2"),
    ],
)
def test_a_bad_gamma_is_one_line_and_exit_2(tmp_path: Path, value: str, message: str) -> None:
    proc = _detect("--gamma", value, str(tmp_path / "any.png"))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr


def test_gamma_with_the_colour_target_is_refused() -> None:
    proc = _detect("--gamma", "srgb", "--target", "colour", "any.png")
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "skyhold vision detect: error: --gamma acts only on --target moon "
        "(--hsv-low/--hsv-high are encoded values) (see skyhold vision detect --help)"
    ]


def test_the_service_takes_the_same_flag() -> None:
    from skyhold.vision_pi.cli import _check_detector_arguments, run_parser

    p = run_parser()
    assert p.parse_args([]).gamma == LINEAR  # today's behaviour for every source
    args = p.parse_args(["--camera", "opencv:0", "--gamma", "2.2"])
    _check_detector_arguments(p, args)
    assert args.gamma == InputCurve("power", 2.2)
    assert "--gamma {linear,srgb,G}" in p.format_help()
