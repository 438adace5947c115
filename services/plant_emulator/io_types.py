"""What crosses the MCU's pins: raw sensor counts in, PWM duties out."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class SensorFrame:
    """One control tick's raw readings, the way the STM32 sees them.

    gyro_p: platform MPU-9150 (x_p, y_p, z_p) in LSB (131 LSB per deg/s, int16).
    gyro_b: base MPU-9150 (x_b, y_b, z_b) in LSB.
    pot_yaw, pot_pitch: 12-bit ADC counts (0..4095) of the psi and theta potentiometers.
    """

    gyro_p: tuple[int, int, int]
    gyro_b: tuple[int, int, int]
    pot_yaw: int
    pot_pitch: int


@dataclass(frozen=True, slots=True)
class Drive:
    """PWM duty of each H-bridge channel in [-1, 1] (sign = direction)."""

    duty_yaw: float
    duty_pitch: float
