"""The batch experiments' fixed settings, importable without numba or python-control.

``skyhold sim``'s parser quotes them in its help and choices, so ``skyhold sim ...
--help`` and a usage error answer at once; the experiments (``experiments.py``,
``sweep.py``, ``compare.py``), which load the compiled plant and the design tool, import
them from here.
"""

from __future__ import annotations

from typing import Any

#: The paper applied its BMI base motions by hand (Sec. V): the base turns about the
#: wrist, not about the yaw axis. Position of the yaw axis from that rotation centre, base
#: axes (m), IDENTIFIED from the aligned yaw BMI (0.25 m -> -33.1 dB, 0.30 -> -31.7 dB;
#: the sign does not matter): with the yaw assembly's 0.036 kg m imbalance (preset) the
#: base's tangential acceleration R alpha = 5.7 m/s^2 at 2.5 Hz gives a 0.20 N m yaw torque.
HAND_PIVOT_M = (0.0, 0.30, 0.0)
#: the true tracking error of a BMI run is scored from this long after the motion starts (s)
TRACK_SETTLE_S = 2.0

#: Ablations: each switches one physical cause off (plant-parameter changes).
ABLATIONS: dict[str, dict[str, Any]] = {
    "full model": {},
    "no joint friction": {"fric_c": (0.0, 0.0), "fric_s": (0.0, 0.0)},
    "no stiction (static = Coulomb)": {"fric_s": "fric_c"},  # copies the Coulomb levels
    "no H-bridge dead time": {"dead_time_s": 0.0},
    "no PWM quantisation": {"pwm_counts": 0},
    "no gyro noise / bias walk": {"gyro_noise": 0.0, "gyro_walk": 0.0},
    "no gyro quantisation": {"gyro_quantise": False},
    "no gyro cross-axis": {"gyro_cross": 0.0},
    "no cable torque": {"cable_k": (0.0, 0.0), "cable_c": (0.0, 0.0)},
    "no yaw mass imbalance (balanced)": {"imbalance_yaw": (0.0, 0.0)},
    "base turned about the yaw axis (no pivot offset)": {"base_pivot_m": (0.0, 0.0, 0.0)},
    "no MCU latency": {"latency_s": 0.0},
    "no pixel quantisation": {"cam_quantise": False},
    "no camera latency": {"cam_latency_s": 0.0},
}

#: ``sim sweep``'s analysis window per frequency: at least this many cycles and this
#: many seconds
SWEEP_CYCLES = 8
SWEEP_MIN_ANALYSIS_S = 2.0

#: ``sim compare``'s gimbal orientation (deg), TRACK on every case
COMPARE_PSI_DEG = -45.0
COMPARE_THETA_DEG = 45.0
#: ``sim compare``'s seconds of base motion per case (after 2 s of calibration and
#: lock-on), and with ``--quick``
COMPARE_DURATION_S = 15.0
COMPARE_QUICK_DURATION_S = 3.0
