"""Base motions, the sim CLI and the paper table (a short seeded run)."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from skyhold.plant_emulator import experiments, sim_cli
from skyhold.plant_emulator.base_motion import CsvReplay, RandomVehicle, Ship, sine
from skyhold.schemas.profiles import load_profile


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


def test_sim_bmi_hand_held_pivot_moves_only_the_yaw_test(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--hand-held turns the base about the identified pivot: the yaw assembly's mass
    imbalance then feels the base's linear acceleration (yaw BMI worse); --pivot rejects
    nonsense."""
    args = ["bmi", "--axis", "z", "--amp", "1.2", "--freq", "2.5", "--duration", "4"]
    out = {}
    for name, extra in (
        ("axis", []),
        ("hand", ["--hand-held"]),
        ("pivot", ["--pivot", "0", "0.3", "0"]),
    ):
        f = tmp_path / f"{name}.json"
        assert sim_cli.main([*args, *extra, "--json", str(f)]) == 0
        out[name] = json.loads(f.read_text())["bmi"]["yaw"]["bmi_db"]
    assert out["hand"] == out["pivot"]  # --hand-held is the documented pivot
    assert out["hand"] > out["axis"] + 2.0  # the imbalance torque costs isolation
    with pytest.raises(SystemExit) as exc:  # refused by the parser, before any run
        sim_cli.main([*args, "--pivot", "0", "nan", "0"])
    assert exc.value.code == 2
    assert "--pivot" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # one or the other
        sim_cli.main([*args, "--hand-held", "--pivot", "0", "0.3", "0"])


def test_sim_bmi_csv(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    t = np.arange(0, 6, 0.002)
    f = tmp_path / "base.csv"
    rows = "\n".join(f"{x:.3f},0,{0.5 * np.sin(2 * np.pi * 2 * x):.6f},0" for x in t)
    f.write_text("t,wx,wy,wz\n" + rows + "\n")
    out = tmp_path / "r.json"
    assert (
        sim_cli.main(["bmi", "--csv", str(f), "--axis", "y", "--duration", "5", "--json", str(out)])
        == 0
    )
    res = json.loads(out.read_text())
    assert res["bmi"]["pitch"]["bmi_db"] < -20


@pytest.mark.timeout(90)
def test_sim_paper_short_is_seeded_and_scores_only_what_the_paper_measured(
    tmp_path: Path,
) -> None:
    from skyhold.plant_emulator import experiments

    out = tmp_path / "paper.json"
    code = sim_cli.main(["paper", "--short", "--json", str(out)])
    data = json.loads(out.read_text())
    rows = {r["key"]: r for r in data["metrics"]}
    assert code == (1 if any(r["pass"] is False for r in rows.values()) else 0)
    for r in rows.values():
        assert set(r) == {"key", "name", "unit", "paper", "skyhold", "tolerance", "pass"}
    # one table of references: every row, its tolerance text and its check, in order
    assert list(rows) == [ref.key for ref in experiments.REFERENCES]
    for ref in experiments.REFERENCES:
        r = rows[ref.key]
        assert r["tolerance"] == ref.tolerance() and r["paper"] == ref.paper
        assert r["pass"] == ref.check(r["skyhold"])
    # scored: exactly what the paper measured on its rig (Table I, Sec. V, Sec. VI)
    scored = {k for k, r in rows.items() if r["pass"] is not None}
    assert scored == {
        "bmi_pitch",
        "bmi_yaw",
        "bmi_cross_yp",
        "bmi_cross_zp",
        "step_overshoot",
        "step_settling",
        "track_overshoot_pitch",
        "still_jitter_pitch",
        "still_jitter_yaw",
        "dyn_jitter_pitch",
        "dyn_jitter_yaw",
        "tracking_error",
    }
    for k in ("bmi_pitch", "bmi_yaw", "bmi_cross_yp", "step_overshoot", "tracking_error"):
        assert rows[k]["pass"] is True, rows[k]
    # design values are information beside the design tool's and the twin's figures
    for axis in ("yaw", "pitch"):
        assert rows[f"rate_bandwidth_{axis}_design"]["skyhold"] == pytest.approx(38.0, abs=0.1)
        full = rows[f"rate_bandwidth_{axis}_full_torque"]
        assert full["pass"] is None and "twin full model" in full["name"]
        # the identified dead band costs the full model bandwidth: the physics, asserted
        assert full["skyhold"] < 38.0 - 5.0
        assert rows[f"track_bandwidth_{axis}_full"]["skyhold"] == pytest.approx(1.0, rel=0.2)
    assert rows["track_overshoot_yaw"]["pass"] is None  # circular, information only
    # seeded: the same seed gives the same table
    out2 = tmp_path / "paper2.json"
    sim_cli.main(["paper", "--short", "--json", str(out2)])
    assert json.loads(out2.read_text())["metrics"] == data["metrics"]


def test_reference_tolerances_generate_text_and_check() -> None:
    from skyhold.plant_emulator import sim_plots
    from skyhold.plant_emulator.experiments import Ref

    r = Ref("k", "n", "dB", -34.4, "src", "abs", 3.0)
    assert (r.tolerance(), r.check(-31.4), r.check(-31.3)) == ("+-3 dB", True, False)
    r = Ref("k", "n", "%", 8.0, "src", "range", 4.0, 12.0)
    assert (r.tolerance(), r.check(12.0), r.check(3.9)) == ("4-12 %", True, False)
    r = Ref("k", "n", "mrad", 1.0, "src", "factor", 2.0)
    assert (r.tolerance(), r.check(0.5), r.check(2.01)) == ("factor 2", True, False)
    assert r.check(math.nan) is False
    r = Ref("k", "n", "Hz", 38.0, "src", "info")
    assert (r.tolerance(), r.check(1.0)) == ("info", None)
    # the summary figure reads the same text back as the same band
    assert sim_plots.tolerance_band(8.0, "4-12 %") == pytest.approx((0.5, 1.5))


@pytest.mark.timeout(60)
def test_measured_frequency_response_without_dead_band_matches_design() -> None:
    """With the H-bridge dead time and friction off, the stepped-sine rate loop on the
    batch simulator reproduces the linear design (38 Hz within 15 %). The paper profile:
    the design's loops (skyhold's friction and dead-time compensation would push a plant
    without friction and dead time)."""
    from dataclasses import replace

    from skyhold.plant_emulator import experiments
    from skyhold.plant_emulator.plant_params import load_preset
    from skyhold.schemas.profiles import load_profile

    p = replace(load_preset(), dead_time_s=0.0, fric_c=(0.0, 0.0), fric_s=(0.0, 0.0))
    fr = experiments.frequency_response("rate", "pitch", plant=p, profile=load_profile("paper"))
    assert fr.gain_db[0] == pytest.approx(0.0, abs=0.5)  # unity at low frequency
    assert fr.bandwidth_hz == pytest.approx(38.0, rel=0.15)
    assert fr.resonance_db < 3.0
    with pytest.raises(ValueError, match="loop must be"):
        experiments.frequency_response("nope", "yaw")


@pytest.mark.timeout(120)
def test_ablation_shows_which_cause_sets_the_floor(tmp_path: Path) -> None:
    """The two causes the docs name for the pitch BMI floor (friction x dead band) each
    remove most of it; only the dead band costs rate-loop bandwidth."""
    out = tmp_path / "ablation.json"
    causes = ["full model", "no joint friction", "no H-bridge dead time"]
    args = ["ablation", "--duration", "4", "--json", str(out)]
    assert sim_cli.main(args + [x for c in causes for x in ("--cause", c)]) == 0
    rows = {r["cause off"]: r for r in json.loads(out.read_text())}
    assert list(rows) == causes
    full = rows["full model"]
    assert -38.0 < full["BMI pitch dB"] < -31.0
    assert rows["no joint friction"]["BMI pitch dB"] < full["BMI pitch dB"] - 10.0
    assert rows["no H-bridge dead time"]["BMI pitch dB"] < full["BMI pitch dB"] - 10.0
    assert rows["no H-bridge dead time"]["rate BW pitch Hz"] > full["rate BW pitch Hz"] + 5.0
    assert abs(rows["no joint friction"]["rate BW pitch Hz"] - full["rate BW pitch Hz"]) < 2.0
    with pytest.raises(SystemExit):
        sim_cli.main(["ablation", "--cause", "no such cause"])


@pytest.mark.parametrize(
    ("header", "scale"),
    [
        ("t,wx,wy,wz", 1.0),
        ("t_s,wx_rad_s,wy_rad_s,wz_rad_s", 1.0),
        ("t_s,wx_deg_s,wy_deg_s,wz_deg_s", np.pi / 180),
        (" T_S , WX_DEG_S,wy_deg_s , wz_deg_s", np.pi / 180),
        (None, 1.0),  # headerless: t,wx,wy,wz in s, rad/s
    ],
)
def test_csv_named_columns_units_and_headerless(
    tmp_path: Path, header: str | None, scale: float
) -> None:
    f = tmp_path / "imu.csv"
    body = "0,1,2,3\n0.01,4,5,6\n"
    f.write_text(body if header is None else header + "\n" + body)
    r = CsvReplay.load(f)
    assert r.t.tolist() == [0.0, 0.01]
    assert r.w == pytest.approx(np.array([[1, 2, 3], [4, 5, 6]]) * scale)


def test_csv_any_order_and_extra_columns(tmp_path: Path) -> None:
    f = tmp_path / "log.csv"
    f.write_text("ax,wz_deg_s,t_s,wy,wx_rad_s\n9,180,0,2,1\n9,90,0.5,3,4\n")
    r = CsvReplay.load(f)
    assert r.t.tolist() == [0.0, 0.5]
    assert r.w == pytest.approx(np.array([[1, 2, np.pi], [4, 3, np.pi / 2]]))


@pytest.mark.parametrize(
    ("text", "where"),
    [
        ("time,gx,gy,gz\n0,0,0,0\n1,0,0,0\n", ":1: cannot use the header"),
        ("t,wx,wx,wz\n0,0,0,0\n1,0,0,0\n", ":1: cannot use the header"),
        ("0,0,0\n1,0,0\n", ":1: headerless line with 3 columns"),
        ("", ": empty file"),
        ("t,wx,wy,wz\n0,0,0,0\n", ": needs at least two samples"),
    ],
)
def test_csv_unreadable_says_what_was_expected(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, where: str
) -> None:
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(ValueError, match=where) as exc:
        CsvReplay.load(f)
    assert "\n" not in str(exc.value)
    assert "t or t_s" in str(exc.value)
    assert sim_cli.main(["bmi", "--csv", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("skyhold sim bmi: error: --csv: ")


def test_csv_missing_or_binary_file_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    b = tmp_path / "bin.csv"
    b.write_bytes(b"\xff\xfe\x00\x01garbage")
    for path in (tmp_path / "nope.csv", tmp_path, b):
        assert sim_cli.main(["bmi", "--csv", str(path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(path) in err[0], err


def test_tracking_step_overshoot_does_not_grow_with_the_step_size() -> None:
    """The skyhold profile's yaw tracking step on the twin: a linear loop's overshoot does
    not depend on the step size, and the braking curve keeps it so where the motor's torque
    would limit the deceleration (43 mrad: the P loop alone asks for 25 rad/s^2 of braking,
    the yaw axis holds ~15, and it overshot by 16 %). Without the braking curve
    (track_yaw_decel_rad_s2 = 0) the growth is back."""
    sky = load_profile("skyhold")
    small = experiments.step_run("yaw", 0.010, 1.0, profile=sky)["overshoot_pct"]
    big = experiments.step_run("yaw", 0.043, 1.0, profile=sky)["overshoot_pct"]
    assert big <= small + 1.0, (small, big)
    off = replace(sky, params={**sky.params, "track_yaw_decel_rad_s2": 0.0})
    assert experiments.step_run("yaw", 0.043, 1.0, profile=off)["overshoot_pct"] > 2 * small


def test_tracking_integral_adds_no_overshoot_to_a_step() -> None:
    """A 43 mrad pitch step (skyhold profile): the tracking integral is for slow errors
    (its clamp, 0.05 rad/s, is kp x 1.6 mrad), so integrating the step's own transient only
    winds it up to its clamp and overshoots by it (2.7 % on main against 0.03 % without
    the integral). Held beyond track_i_limit_rad_s / kp, it adds at most 0.5 % here."""
    sky = load_profile("skyhold")
    on = experiments.step_run("pitch", 0.043, 1.0, profile=sky)["overshoot_pct"]
    no_i = replace(sky, params={**sky.params, "track_pitch_ki": 0.0})
    off = experiments.step_run("pitch", 0.043, 1.0, profile=no_i)["overshoot_pct"]
    assert on <= off + 0.5, (on, off)
