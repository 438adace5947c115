"""Tukey's biweight, shared by the robust fits (the limb's Tukey circle,
:func:`~skyhold.vision_pi.circle_fit.robust_circle`; the smear's harmonic,
:func:`~skyhold.vision_pi.edge_blur.robust_harmonic_fit`)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def tukey_weights(residuals: FloatArray, scale: float | FloatArray) -> FloatArray:
    """Tukey's biweight (1 - u^2)^2 of each residual, u = residual / ``scale`` (the
    residuals' unit: px or px^2; ``scale`` is the biweight's constant times their
    robust sigma, or an array of them broadcast against the residuals), 0 where
    |u| >= 1: a residual beyond ``scale`` has no weight."""
    u = residuals / scale
    return np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)
