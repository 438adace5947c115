"""The held-out check: its command line, and that a case it prints is measured."""

from __future__ import annotations

import pytest

from . import heldout


@pytest.mark.parametrize(
    "argv",
    [["nosuch"], ["robust", "--frames", "0"], ["robust", "--modes", "1x1"],
     ["optics", "--kinds", "maria"], ["robust", "--frames", "many"]],
)  # fmt: skip
def test_usage_errors_exit_2_with_one_line(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert heldout.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err and err[-1].startswith(("heldout:", "usage:", "python -m tests.vision_pi.heldout"))


def test_one_case_prints_its_frames_and_totals(capsys: pytest.CaptureFixture[str]) -> None:
    """Maria at 640x480 on held-out seeds: each frame found near the truth (the bound
    is the measurement's business: frame 1 of the full Moon is 0.157 px, over 0.1)."""
    argv = ["robust", "--frames", "2", "--modes", "640x480", "--kinds", "maria"]
    assert heldout.main(argv) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 4 + 1  # 4 phases + totals
    full = next(s for s in lines if " full " in s).split()
    errs = [float(x) for x in full[full.index("errs") + 1 : -1]]
    assert len(errs) == 2 and max(errs) < 1.0
    assert (full[-1] == "MISS") == (max(errs) > 0.1)
    assert lines[-1].startswith("out of bound: ") and " of 4 cases, " in lines[-1]


def test_held_out_seeds_differ_from_the_suites() -> None:
    ours = heldout.errors("robust", "640x480", "maria", "full", 1, heldout.DEFAULT_OFFSET)
    suite = heldout.errors("robust", "640x480", "maria", "full", 1, 0)
    assert ours != suite
