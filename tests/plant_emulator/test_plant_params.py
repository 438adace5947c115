"""The plant presets: datasheet identities hold and a malformed preset is a clear error."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from skyhold.plant_emulator.plant_params import (
    PRESETS,
    PresetError,
    load_preset,
    parse_preset,
    preset_text,
)


@pytest.mark.parametrize("name", PRESETS)
def test_motor_constants_obey_the_dc_motor_identities(name: str) -> None:
    """An ironless DC motor's torque constant (N m/A) equals its back-EMF constant
    (V s/rad), and the catalogue's mechanical time constant R J / (kt ke) is a few ms for
    the 3257 CR class: a transcription slip in one of the four values breaks one of them."""
    p = load_preset(name)
    assert p.motor_kt == pytest.approx(p.motor_ke, rel=0.01)
    # 4.42 mV/rpm = 0.0422 V s/rad; the catalogue writes kE in mV/rpm
    assert p.motor_ke * 1e3 * 2 * math.pi / 60 == pytest.approx(4.42, rel=0.01)
    tau_m = p.motor_r * p.motor_j / (p.motor_kt * p.motor_ke)
    assert 2e-3 < tau_m < 10e-3
    # electrical time constant L / R well below the 38 Hz loop's time scale
    assert p.motor_l / p.motor_r < 1e-3


def test_a_plant_file_loads_like_the_packaged_preset(tmp_path: Path) -> None:
    f = tmp_path / "my-rig.toml"
    f.write_text(preset_text("modeller"))
    assert load_preset(str(f)) == load_preset("modeller")
    assert parse_preset(preset_text("etx90")) == load_preset("etx90")


def _edit(old: str, new: str) -> str:
    text = preset_text("modeller")
    assert old in text
    return text.replace(old, new, 1)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('name = "x"\n[motor\n', r"my.toml: not valid TOML: .*\(at line 2, column 7\)"),
        (_edit("resistance_ohm = 1.73\n", ""), r"\[motor\] resistance_ohm: missing key"),
        (_edit("[cable.pitch]", "[cable.pitchh]"), r"\[cable.pitch\]: missing table"),
        (_edit("resistance_ohm = 1.73", 'resistance_ohm = "1.73"'), "expected a number"),
        (_edit("resistance_ohm = 1.73", "resistance_ohm = -1.73"), r"must be > 0, got -1.73"),
        (_edit("pwm_counts = 2400", "pwm_counts = 2400.5"), "expected an integer"),
        (_edit("static_nm = 0.026", "static_nm = 0.001"), r"\[friction.yaw\] static_nm: must be"),
        (_edit("[0.0, 0.0164, 0.0]", "[0.0, 0.0164, 0.5]"), r"\[platform\] inertia: must be sym"),
        (_edit("dead_time_s = 2.0e-6", "dead_time_s = 30e-6"), "fit in one PWM period"),
        (_edit("inertia_diag = [0.020, 0.008, 0.024]", "inertia_diag = [0.02]"), "list of 3"),
    ],
)
def test_a_bad_plant_file_is_a_clear_error(tmp_path: Path, text: str, message: str) -> None:
    f = tmp_path / "my.toml"
    f.write_text(text)
    with pytest.raises(PresetError, match=message):
        load_preset(str(f))


def test_unknown_preset_and_unreadable_file(tmp_path: Path) -> None:
    with pytest.raises(PresetError, match="unknown preset 'nope': choose one of modeller"):
        load_preset("nope")
    with pytest.raises(PresetError, match="cannot read plant file"):
        load_preset(str(tmp_path / "missing.toml"))
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(PresetError, match="cannot read plant file"):
        load_preset(str(tmp_path / "bin.toml"))


def test_cli_prints_a_preset_and_rejects_a_bad_plant_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from skyhold.plant_emulator import cli, sim_cli

    assert cli.main(["preset", "etx90"]) == 0
    assert parse_preset(capsys.readouterr().out) == load_preset("etx90")
    bad = tmp_path / "bad.toml"
    bad.write_text(_edit("resistance_ohm = 1.73", "resistance_ohm = 0"))
    assert sim_cli.main(["step", "--preset", str(bad)]) == 2
    assert "resistance_ohm: must be > 0" in capsys.readouterr().err
    assert cli.main(["design", "--preset", str(bad)]) == 2
    assert "resistance_ohm: must be > 0" in capsys.readouterr().err
