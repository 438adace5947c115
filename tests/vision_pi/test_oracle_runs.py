"""The what-if tool: its shading swap is the renderer's and is undone; bad kinds refused."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skyhold.vision_pi import phase_bias

from . import oracle_runs
from .render import Mare, Scene


def test_model_shading_is_the_scenes_inside_the_block_and_restored_after() -> None:
    sc = Scene.for_mode(
        "640x480", phase=math.radians(90.0), limb_angle=0.4, law="minnaert", law_k=0.7,
        maria=(Mare((0.6, 0.0, 0.8), 0.3, 0.5),),
    )  # fmt: skip
    own = phase_bias.shading  # (its law_l argument, 0.6 below, is ignored in the block)
    x = np.linspace(-0.9, 0.9, 41)[None, :]
    y = np.zeros_like(x)
    with oracle_runs.model_shading(sc, with_maria=False):
        plain = phase_bias.shading(x, y, 0.4, math.radians(90.0), 0.6)
    with oracle_runs.model_shading(sc, with_maria=True):
        dark = phase_bias.shading(x, y, 0.4, math.radians(90.0), 0.6)
    assert phase_bias.shading is own
    assert float(plain.max()) > 0.0
    assert np.all(dark <= plain + 1e-12) and float((plain - dark).max()) > 0.1  # the mare


def test_an_unknown_kind_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert oracle_runs.main(["bogus"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("oracle_runs: unknown kind 'bogus'") and "\n" not in err
