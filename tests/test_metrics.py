"""skyhold.metrics against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from skyhold import metrics

FS = 1000.0


def _t(duration: float, fs: float = FS) -> np.ndarray:
    return np.arange(0.0, duration, 1.0 / fs)


@pytest.mark.parametrize("freq_hz", [None, 1.5])
def test_bmi_pure_sine_exact_db(freq_hz: float | None) -> None:
    t = _t(10.0)
    w = 2 * np.pi * 1.5
    base = 0.5 * np.sin(w * t)
    ratio = 10 ** (-30.0 / 20)
    plat = 0.5 * ratio * np.sin(w * t - 0.7) + 0.001  # phase lag and offset do not matter
    r = metrics.bmi_db(t, base, plat, freq_hz=freq_hz)
    assert r.bmi_db == pytest.approx(-30.0, abs=0.01)
    assert r.base_amplitude == pytest.approx(0.5, rel=1e-3)
    assert r.frequency_hz == pytest.approx(1.5, rel=1e-3)
    assert r.cycles >= 13


def test_bmi_with_noise_and_uneven_sampling_is_robust() -> None:
    rng = np.random.default_rng(1)
    t = np.sort(rng.uniform(0.0, 20.0, 20000))  # uneven sample times
    w = 2 * np.pi * 2.0
    base = 1.1 * np.sin(w * t) + rng.normal(0, 0.1, t.shape)
    ratio = 10 ** (-34.4 / 20)
    plat = 1.1 * ratio * np.sin(w * t + 1.0) + rng.normal(0, 0.01, t.shape)
    plat += 0.01 * np.sin(2 * np.pi * 13.0 * t)  # an unrelated vibration
    r = metrics.bmi_db(t, base, plat)
    assert r.bmi_db == pytest.approx(-34.4, abs=0.5)
    # hysteresis: noise at the zero crossings must not create extra cycles
    assert r.cycles == pytest.approx(39, abs=1)


def test_bmi_by_axis_aligned_and_cross_coupled() -> None:
    t = _t(8.0)
    w = 2 * np.pi * 1.5
    base = 0.5 * np.sin(w * t)
    out = metrics.bmi_by_axis(
        t,
        base,
        {
            "pitch": 0.5 * 10 ** (-30 / 20) * np.sin(w * t),
            "yaw": 0.5 * 10 ** (-26.3 / 20) * np.cos(w * t),
        },
    )
    assert out["pitch"].bmi_db == pytest.approx(-30.0, abs=0.01)
    assert out["yaw"].bmi_db == pytest.approx(-26.3, abs=0.01)


def test_bmi_rejects_signal_without_cycles() -> None:
    t = _t(0.3)
    with pytest.raises(ValueError, match="cycle"):
        metrics.bmi_db(t, np.sin(2 * np.pi * 1.0 * t), np.zeros_like(t))
    with pytest.raises(ValueError, match="same length"):
        metrics.bmi_db(t, np.sin(t), np.zeros(3))


def test_cycle_bounds_zero_crossings_interpolated() -> None:
    t = _t(3.0)
    b = metrics.cycle_bounds(t, np.sin(2 * np.pi * 2.0 * t - 1.0))
    expected = (1.0 / (2 * np.pi) + np.arange(6)) / 2.0  # starts below -h: first one counts
    np.testing.assert_allclose(b, expected, atol=1e-5)


def test_jitter_closed_form() -> None:
    t = _t(5.0)  # 10 whole cycles of 2 Hz
    w = 2 * np.pi * 2.0
    amp = 2e-3  # rad
    rate = -amp * w * np.sin(w * t) + 0.01  # angle = amp cos(wt) - amp + 0.01 t
    r = metrics.jitter(t, rate)
    assert r.max_mrad == pytest.approx(2.0, rel=2e-3)
    assert r.rms_mrad == pytest.approx(2.0 / math.sqrt(2), rel=2e-3)


def test_tracking_error_radial_and_nan_skipped() -> None:
    e = np.array([[3e-3, 4e-3], [np.nan, np.nan], [-3e-3, -4e-3], [0.0, 0.0]])
    r = metrics.tracking_error(e)
    assert r.samples == 3
    assert r.max_mrad == pytest.approx(5.0)
    assert r.rms_mrad == pytest.approx(math.sqrt(50.0 / 3.0))
    r1 = metrics.tracking_error([1e-3, -2e-3])
    assert r1.rms_mrad == pytest.approx(math.sqrt(2.5))
    with pytest.raises(ValueError):
        metrics.tracking_error([np.nan])


def _second_order(t: np.ndarray, zeta: float, wn: float) -> np.ndarray:
    wd = wn * math.sqrt(1 - zeta**2)
    phi = math.acos(zeta)
    return 1 - np.exp(-zeta * wn * t) / math.sqrt(1 - zeta**2) * np.sin(wd * t + phi)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_step_second_order_closed_form(direction: float) -> None:
    zeta, wn = 0.63, 4.0  # about 8 % overshoot like the paper's tracking loop
    t = np.arange(-0.5, 6.0, 1e-3)
    unit = np.where(t >= 0, _second_order(np.clip(t, 0, None), zeta, wn), 0.0)
    y = 2.0 + direction * 0.3 * unit
    r = metrics.step_response(t, y, t_step=0.0, final=2.0 + direction * 0.3)
    expected_os = 100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert r.overshoot_pct == pytest.approx(expected_os, abs=0.01)
    assert r.initial == pytest.approx(2.0)

    def f(x: float, level: float) -> float:
        return float(_second_order(np.array([x]), zeta, wn)[0]) - level

    tp = math.pi / (wn * math.sqrt(1 - zeta**2))
    t10 = brentq(f, 1e-6, tp, args=(0.1,))
    t90 = brentq(f, 1e-6, tp, args=(0.9,))
    assert r.rise_time_s == pytest.approx(t90 - t10, abs=2e-4)
    # exact settling: last crossing of the 2 % band, found on the analytic curve
    grid = np.arange(0.0, 6.0, 1e-3)
    out = np.flatnonzero(np.abs(_second_order(grid, zeta, wn) - 1) > 0.02)
    last = grid[out[-1]]
    lvl = 1.02 if _second_order(np.array([last]), zeta, wn)[0] > 1 else 0.98
    ts = brentq(f, last, last + 1e-3, args=(lvl,))
    assert r.settling_time_s == pytest.approx(ts, abs=1e-4)


def test_step_error_signal_decaying_to_zero() -> None:
    t = np.arange(0.0, 5.0, 1e-3)
    err = 10e-3 * (1 - _second_order(t, 0.6, 5.0))  # tracking error after a 10 mrad step
    r = metrics.step_response(t, err, initial=10e-3, final=0.0)
    assert r.overshoot_pct == pytest.approx(100 * math.exp(-0.6 * math.pi / 0.8), abs=0.01)


def test_step_not_settled_and_zero_step() -> None:
    t = np.arange(0.0, 1.0, 1e-3)
    r = metrics.step_response(t, np.sin(20 * t), initial=0.0, final=1.0)
    assert r.settling_time_s is None
    with pytest.raises(ValueError, match="zero"):
        metrics.step_response(t, np.ones_like(t), initial=1.0, final=1.0)
