"""Base motions, the sim CLI and the paper table (a short seeded run)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from skyhold.plant_emulator import sim_cli
from skyhold.plant_emulator.base_motion import CsvReplay, RandomVehicle, Ship, sine


def test_csv_replay_errors_name_the_line(tmp_path: Path) -> None:
    f = tmp_path / "bad.csv"
    f.write_text("t,wx,wy,wz\n0,0,0,0\n0.1,0,abc,0\n")
    with pytest.raises(ValueError, match=r"bad.csv:3: not a number"):
        CsvReplay.load(f)
    f.write_text("t,wx,wy,wz\n0,0,0,0\n0.1,0,0\n")
    with pytest.raises(ValueError, match=r":3: expected 4 columns"):
        CsvReplay.load(f)
    f.write_text("t,wx,wy,wz\n0,0,0,0\n0,0,0,1\n")
    with pytest.raises(ValueError, match=r":3: time 0.0 does not increase"):
        CsvReplay.load(f)


def test_profiles() -> None:
    t = np.linspace(0, 20, 20001)
    w, _ = RandomVehicle(duration_s=20, seed=3).rates(t)
    assert np.max(np.abs(w)) == pytest.approx(0.05, rel=0.05)
    spec = np.abs(np.fft.rfft(w[:, 1]))
    f = np.fft.rfftfreq(t.size, t[1] - t[0])
    assert (spec[f < 5] ** 2).sum() > 0.99 * (spec**2).sum()  # power below 5 Hz
    w2, _ = RandomVehicle(duration_s=20, seed=3).rates(t)
    assert np.array_equal(w, w2)  # seeded
    ws, _ = Ship().rates(t)
    assert np.max(np.abs(ws[:, 0])) > np.max(np.abs(ws[:, 2]))
    w3, dw3 = sine("x", 1.0, 2.0).rates(t)
    assert np.allclose(np.gradient(w3[:, 0], t), dw3[:, 0], atol=0.02)


def test_sim_bmi_csv(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    t = np.arange(0, 6, 0.002)
    f = tmp_path / "base.csv"
    rows = "\n".join(f"{x:.3f},0,{0.5 * np.sin(2 * np.pi * 2 * x):.6f},0" for x in t)
    f.write_text("t,wx,wy,wz\n" + rows + "\n")
    out = tmp_path / "r.json"
    assert (
        sim_cli.main(["bmi", "--csv", str(f), "--axis", "y", "--seconds", "5", "--json", str(out)])
        == 0
    )
    res = json.loads(out.read_text())
    assert res["bmi"]["pitch"]["bmi_db"] < -20


@pytest.mark.timeout(60)
def test_sim_paper_short_is_seeded_and_reports_every_metric(tmp_path: Path) -> None:
    out = tmp_path / "paper.json"
    code = sim_cli.main(["paper", "--short", "--json", str(out)])
    data = json.loads(out.read_text())
    rows = {r["name"]: r for r in data["metrics"]}
    assert code == (1 if any(r["pass"] is False for r in rows.values()) else 0)
    for r in rows.values():
        assert set(r) == {"name", "unit", "paper", "skyhold", "tolerance", "pass"}
    # what the model reproduces (see docs/paper-results.md for what it does not)
    assert rows["BMI cross-axis z_p (same test)"]["pass"] is True
    assert rows["rate loop bandwidth yaw (design model)"]["pass"] is True
    assert rows["rate loop resonance pitch (design model)"]["pass"] is True
    assert rows["tracking loop bandwidth pitch (design model)"]["pass"] is True
    assert rows["stationary jitter yaw (max)"]["pass"] is True
