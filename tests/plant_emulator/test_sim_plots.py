"""``skyhold sim step|bmi|paper --plots DIR``: real (short) runs write readable PNGs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib import image

from skyhold.plant_emulator import experiments, sim_cli, sim_plots
from skyhold.plant_emulator.base_motion import sine

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _assert_png(path: Path) -> None:
    """A real figure: PNG signature, a non-trivial size, readable, not one flat colour."""
    assert path.is_file(), path
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, path
    assert len(data) > 20_000, (path, len(data))
    img = image.imread(str(path))
    assert img.ndim == 3 and img.shape[0] >= 400 and img.shape[1] >= 800, img.shape
    assert float(np.std(img[..., :3])) > 0.05, "blank figure"


def _printed_paths(out: str) -> list[str]:
    lines = out.splitlines()
    assert "plots:" in lines, out
    return [ln.strip() for ln in lines[lines.index("plots:") + 1 :] if ln.strip()]


def test_step_writes_the_step_figure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "new" / "plots"  # created, parents too
    rc = sim_cli.main(["step", "--axis", "pitch", "--duration", "2", "--plots", str(folder)])
    assert rc == 0
    printed = _printed_paths(capsys.readouterr().out)
    assert printed == [str(folder / "step_pitch.png")]
    _assert_png(folder / "step_pitch.png")


def test_bmi_writes_the_rates_figure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = sim_cli.main(["bmi", "--axis", "z", "--duration", "3", "--plots", str(tmp_path)])
    assert rc == 0
    assert _printed_paths(capsys.readouterr().out) == [str(tmp_path / "bmi_zb.png")]
    _assert_png(tmp_path / "bmi_zb.png")


def test_paper_writes_every_figure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = sim_cli.main(["paper", "--short", "--plots", str(tmp_path)])
    assert rc in (0, 1)  # the figures come also when a tolerance fails
    names = [Path(p).name for p in _printed_paths(capsys.readouterr().out)]
    assert names == [
        "bmi_aligned_pitch.png",
        "bmi_aligned_yaw.png",
        "bmi_cross_coupled.png",
        "step_yaw.png",
        "step_pitch.png",
        "rate_loop_response.png",
        "tracking_loop_response.png",
        "paper_summary.png",
    ]
    for name in names:
        _assert_png(tmp_path / name)


def test_traces_leave_the_results_unchanged() -> None:
    """Collecting plot data changes neither the numbers nor the returned keys."""
    tr: dict[str, Any] = {}
    assert experiments.step_run("yaw", 0.15, 1.5, traces=tr) == experiments.step_run(
        "yaw", 0.15, 1.5
    )
    assert set(tr) >= {"t", "command", "response", "error", "result"}
    assert tr["t"].shape == tr["response"].shape
    b: dict[str, Any] = {}
    args = (sine("y", 1.1, 2.0), "y", 0.0, 0.0, 3.0, 2.0)
    assert experiments.bmi_run(*args, traces=b) == experiments.bmi_run(*args)
    assert b["t"].shape == b["base"].shape == b["pitch"].shape == b["yaw"].shape


@pytest.mark.parametrize("command", ["step", "bmi", "paper"])
@pytest.mark.parametrize("kind", ["file", "under a file"])
def test_a_bad_dir_exits_2_before_running(
    command: str,
    kind: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def no_run(*_: Any, **__: Any) -> Any:
        raise AssertionError("the experiment ran before --plots was checked")

    for name in ("step_run", "bmi_run", "paper_table"):
        monkeypatch.setattr(experiments, name, no_run)
    f = tmp_path / "a-file"
    f.write_text("x")
    bad = f if kind == "file" else f / "plots"
    assert sim_cli.main([command, "--plots", str(bad)]) == 2
    cap = capsys.readouterr()
    assert cap.out == ""
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1, cap.err
    assert lines[0].startswith(f"skyhold sim {command}: error: --plots: ")
    assert str(bad) in lines[0]
    assert ("not a directory" in lines[0]) or ("Not a directory" in lines[0])
    assert f.read_text() == "x"


@pytest.mark.parametrize("command", ["step", "bmi", "paper"])
def test_help_explains_the_flag(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        sim_cli.main([command, "--help"])
    assert exc.value.code == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "--plots DIR" in out
    assert "PNG figures" in out


@pytest.mark.parametrize(
    ("paper", "tolerance", "band"),
    [
        (-34.4, "+-3 dB", ((-34.4 + 3) / -34.4, (-34.4 - 3) / -34.4)),
        (38.0, "+-15 %", (0.85, 1.15)),
        (8.0, "4-12 %", (0.5, 1.5)),
        (12.3, "factor 2", (0.5, 2.0)),
        (3.0, "< 3 dB", (0.0, 1.0)),
        (0.0, "none (< 1 dB)", None),
        (38.0, "prediction", None),
        (38.0, "info", None),
    ],
)
def test_tolerance_band(paper: float, tolerance: str, band: tuple[float, float] | None) -> None:
    got = sim_plots.tolerance_band(paper, tolerance)
    if band is None:
        assert got is None
    else:
        assert got == pytest.approx(band)
