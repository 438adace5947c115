"""``skyhold sim step|bmi|paper --plots DIR``: real (short) runs write readable PNGs."""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib import image
from matplotlib.figure import Figure

from skyhold import plot_style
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
    assert ("exists and is not a folder" in lines[0]) or ("Not a directory" in lines[0])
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


# ------------------------------------------------------------------ the figures read back
@pytest.fixture
def kept(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[Figure]]:
    """The figures the plot functions make, kept open after they are saved."""
    figs: list[Figure] = []
    real_close = plt.close
    monkeypatch.setattr(plt, "close", figs.append)
    yield figs
    for fig in figs:
        real_close(fig)


def test_bmi_figure_shows_rates_in_deg_per_s(tmp_path: Path, kept: list[Figure]) -> None:
    b: dict[str, Any] = {}
    experiments.bmi_run(sine("y", 1.1, 2.0), "y", 0.0, 0.0, 3.0, 2.0, traces=b)
    sim_plots.bmi_figure(b, tmp_path / "bmi.png", "test")
    (fig,) = kept
    labels = plot_style.axis_labels(fig)
    assert labels == ["base rate (deg/s)", "time (s)", "platform LOS rate (deg/s)"]
    base = fig.axes[0].get_lines()[0].get_ydata()
    assert float(np.nanmax(np.abs(base))) == pytest.approx(math.degrees(1.1), rel=0.02)
    assert "deg/s" in fig.axes[0].get_title() and "rad/s" not in fig.axes[0].get_title()


def test_step_figure_shows_angles_in_mrad(tmp_path: Path, kept: list[Figure]) -> None:
    tr: dict[str, Any] = {}
    experiments.step_run("yaw", 0.15, 1.5, traces=tr)
    sim_plots.step_figure(tr, tmp_path / "step.png")
    (fig,) = kept
    labels = plot_style.axis_labels(fig)
    assert "yaw angle (mrad)" in labels and "tracking error (mrad)" in labels
    cmd = fig.axes[0].get_lines()[0].get_ydata()
    assert float(np.nanmax(cmd)) == pytest.approx(150.0)  # 0.15 rad as mrad


def test_summary_labels_are_whole_and_fit(tmp_path: Path, kept: list[Figure]) -> None:
    """No metric name is cut (rows that differ only at the end stay apart), and every
    label lies inside the saved image."""
    long = "BMI cross-coupled y_p (28.93 deg/s, 1.5 Hz about y_b, th=45, psi=-45) and then"
    rows = [
        {"name": long + " A", "skyhold": -29.1, "paper": -30.0, "unit": "dB",
         "tolerance": "+-3 dB", "pass": True},
        {"name": long + " B", "skyhold": -28.3, "paper": -26.3, "unit": "dB",
         "tolerance": "+-3 dB", "pass": True},
        {"name": "yaw tracking step overshoot", "skyhold": 7.7, "paper": 8.0, "unit": "%",
         "tolerance": "factor 2", "pass": True},
    ]  # fmt: skip
    path = Path(sim_plots.summary_figure(rows, tmp_path / "summary.png"))
    (fig,) = kept
    ticks = [t.get_text() for t in fig.axes[0].get_yticklabels()]
    unwrapped = [" ".join(t.split("\n")[:-1]) for t in ticks]
    assert sorted(unwrapped) == sorted(str(r["name"]) for r in rows)
    assert all("…" not in t for t in ticks)
    # the wrapped labels do not run into each other (each row reads on its own)
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    boxes = sorted(
        (t.get_window_extent(renderer) for t in fig.axes[0].get_yticklabels()),
        key=lambda b: b.y0,
    )
    for lower, upper in itertools.pairwise(boxes):
        assert lower.y1 <= upper.y0, (lower, upper)
    img = image.imread(str(path))
    assert img.shape[1] >= 800
