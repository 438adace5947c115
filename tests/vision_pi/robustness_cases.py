"""What the robustness suites share: their cases as pytest parameters with the strict
xfails of the cases measured out of bound, and the table their ``main()`` prints.

A case is (kind, phase, mode): kind a class of difficulty or a PSF, phase a key of the
suite's bounds (px of the frame), mode a camera resolution.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pytest

Case = tuple[str, str, str]


def case_params(
    kinds: Sequence[str],
    phases: Sequence[str],
    modes: Sequence[str],
    bound: dict[str, float],
    not_met: dict[Case, float],
) -> list[Any]:
    """``pytest.param(mode, kind, phase)`` for every case, id ``kind-phase-mode``; a case
    in ``not_met`` is an ``xfail(strict=True)`` naming the error measured (px)."""
    out = []
    for kind in kinds:
        for phase in phases:
            for mode in modes:
                key = (kind, phase, mode)
                marks = (
                    [
                        pytest.mark.xfail(
                            strict=True,
                            reason=f"measured {not_met[key]:.3f} px > {bound[phase]} px bound",
                        )
                    ]
                    if key in not_met
                    else []
                )
                out.append(pytest.param(mode, kind, phase, marks=marks, id="-".join(key)))
    return out


def print_table(
    label: str,
    kinds: Sequence[str],
    phases: Sequence[str],
    modes: Sequence[str],
    bound: dict[str, float],
    errors: Callable[[str, str, str], Sequence[float]],
) -> None:
    """The worst and RMS error (px) of every case, and whether it meets its bound;
    ``errors(mode, kind, phase)`` gives a case's errors (inf for a frame not found)."""
    print(f"{label:>9} {'phase':>9} {'mode':>10} {'max px':>7} {'rms px':>7} {'bound':>5}")
    for kind in kinds:
        for phase in phases:
            for mode in modes:
                e = np.asarray(errors(mode, kind, phase), dtype=np.float64)
                b = bound[phase]
                ok = "ok" if e.max() <= b else "MISS"
                rms = math.sqrt(float(np.mean(e**2)))
                print(
                    f"{kind:>9} {phase:>9} {mode:>10} {e.max():7.3f} {rms:7.3f} {b:5.1f} {ok}",
                    flush=True,
                )
