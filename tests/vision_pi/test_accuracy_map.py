"""tests/vision_pi/accuracy_map.py: the suites' figure and summary, on given cases (the
measuring itself is the suites' own error functions, tested by the suites)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from skyhold.camera_model import CameraModel

from .accuracy_map import CaseResult, draw, from_json, main, summary, to_json

CASES = [
    CaseResult("robust", "blur", "half", "640x480", 0.3, (0.1, 0.754, 0.2)),
    CaseResult("robust", "blur", "half", "2592x1944", 0.3, (0.05, 0.06)),
    CaseResult("robust", "maria", "full", "640x480", 0.1, (0.02, math.inf)),
    CaseResult("optics", "motion", "full", "1296x972", 0.1, (0.01,)),
]


def test_a_case_is_out_when_its_worst_frame_is_over_the_bound() -> None:
    blur, sharp, lost, _ = CASES
    assert blur.out and blur.ratio == pytest.approx(0.754 / 0.3)
    assert not sharp.out and sharp.worst == 0.06
    assert lost.out and lost.ratio == math.inf  # a frame not found counts as out
    px = CameraModel.for_mode("640x480").rad_per_px
    assert blur.worst_rad == pytest.approx(0.754 * px)


def test_summary_counts_the_cases_out_per_suite_and_mode() -> None:
    text = "\n".join(summary(CASES))
    assert "robust: 2 of 3 cases out of bound" in text
    assert "optics: 0 of 1 cases out of bound" in text
    line = next(x for x in summary(CASES) if "640x480" in x)
    assert "2 of 2 out" in line and "blur half 0.754" in line


def test_json_round_trips_with_lost_frames() -> None:
    again = from_json(to_json(CASES))
    assert again == CASES


@pytest.mark.parametrize(
    "text",
    ["{not json", "[]", '{"a": 1}', '[{"suite": "robust"}]', '[{"suite": "r", "kind": "k", '
     '"phase": "p", "mode": "3x3", "bound_px": 0.1, "errors_px": [0.1]}]'],
)  # fmt: skip
def test_a_bad_file_is_a_value_error(text: str) -> None:
    with pytest.raises(ValueError):
        from_json(text)


def test_draw_writes_a_png(tmp_path: Path) -> None:
    out = tmp_path / "map.png"
    draw(CASES, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 5000


def test_main_draws_from_a_file_and_reports_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = tmp_path / "cases.json"
    src.write_text(to_json(CASES))
    png = tmp_path / "map.png"
    assert main(["--from", str(src), "--out", str(png)]) == 0
    assert png.exists() and "robust: 2 of 3" in capsys.readouterr().out
    assert main(["nosuch"]) == 2
    assert main(["--from", str(src), "robust"]) == 2
    assert main(["--from", str(tmp_path / "missing.json")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("error: ") for line in err)
    with pytest.raises(SystemExit) as exc:
        main(["--out"])  # an option without its value: argparse's error, one line
    assert exc.value.code == 2 and len(capsys.readouterr().err.strip().splitlines()) == 1
