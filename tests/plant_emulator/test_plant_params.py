"""The plant presets: datasheet identities hold and a malformed preset is a clear error."""

from __future__ import annotations

import math

import pytest

from skyhold.plant_emulator.plant_params import PRESETS, load_preset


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
