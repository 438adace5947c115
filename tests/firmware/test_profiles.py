"""The control profiles (schemas/profiles.toml) on the C core.

The ``paper`` profile switches every skyhold element off and restores the paper's tracking
gains: with it, the core must produce exactly the bytes the core produced before the
skyhold elements existed (the golden digest below was recorded from commit a653b56, the
last core without them, with this same scenario).
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from pathlib import Path

import numpy as np

from skyhold.plant_emulator.fwcore import FirmwareCore
from skyhold.schemas.params import load_params
from skyhold.schemas.serial_protocol import (
    Command,
    CommandCode,
    FrameEncoder,
    Heartbeat,
    Mode,
    Target,
)

ROOT = Path(__file__).resolve().parents[2]
PROFILES = ROOT / "schemas" / "profiles.toml"
#: sha256 of every TX byte and duty of :func:`scenario` on the pre-#16 core (a653b56)
GOLDEN = "553e66d79f8d9af94e729022f05f22ba64590e8ecb6360a4e8c5e3fac5edb9e2"


def paper_params() -> dict[str, float]:
    """The [paper.params] table of schemas/profiles.toml."""
    data = tomllib.loads(PROFILES.read_text())
    return {k: float(v) for k, v in data["paper"]["params"].items()}


def scenario(params: dict[str, float], ticks: int = 6000) -> str:
    """A seeded open-loop run through calibration, TRACK with targets every 33 ms (some
    jumps, a loss), STABILISE, MANUAL: the digest of all TX bytes and duties."""
    fw = FirmwareCore(params, 1000.0)
    enc = FrameEncoder()
    rng = np.random.default_rng(5)
    h = hashlib.sha256()
    req = 0
    for k in range(ticks):
        if k % 100 == 0:
            fw.feed(enc.encode(Heartbeat(k, 0)))
        if k in (1100, 4000, 5000):
            req += 1
            mode = {1100: Mode.TRACK, 4000: Mode.STABILISE, 5000: Mode.MANUAL}[k]
            fw.feed(enc.encode(Command(req, CommandCode.SET_MODE, mode, 0.0, 0.0)))
        if k > 1100 and k % 33 == 0 and k < 4000:
            lost = 2500 < k < 2700
            u = 1295.5 + 40 * math.sin(k / 300) + rng.normal(0, 0.3)
            v = 971.5 + 30 * math.cos(k / 250) + rng.normal(0, 0.3)
            if k == 3300:
                u += 900  # a jump: rejected
            fw.feed(enc.encode(Target(k & 0xFFFF, u, v, 2592, 1944, not lost, 60000)))
        t = k / 1000
        wave_p = np.array([20 * math.sin(3 * t), 40 * math.sin(2 * t), 30 * math.cos(5 * t)])
        gp = rng.normal(0, 3, 3) + wave_p
        wave_b = np.array([15 * math.sin(1.3 * t), 25 * math.cos(2.2 * t), 10 * math.sin(t)])
        gb = rng.normal(0, 3, 3) + wave_b
        pots = (2048 + int(200 * math.sin(0.5 * t)), 2048 + int(150 * math.cos(0.7 * t)))
        g = [int(x) for x in gp]
        b = [int(x) for x in gb]
        dy, dp = fw.step_counts(g[0], g[1], g[2], b[0], b[1], b[2], pots[0], pots[1])
        h.update(np.array([dy, dp], dtype=np.float32).tobytes())
        h.update(fw.drain())
    return h.hexdigest()


def test_paper_profile_is_bit_identical_to_the_core_before_the_skyhold_elements() -> None:
    assert scenario(paper_params()) == GOLDEN


def test_paper_profile_names_every_skyhold_element_off() -> None:
    p = paper_params()
    for name in (
        "fric_comp_yaw_duty",
        "fric_comp_pitch_duty",
        "deadtime_comp_duty",
        "base_ff_gain",
        "gyro_aid",
        "track_yaw_ki",
        "track_pitch_ki",
        "track_yaw_decel_rad_s2",
        "track_pitch_decel_rad_s2",
    ):
        assert p[name] == 0.0, name


def test_skyhold_profile_differs_from_paper_and_is_the_params_defaults() -> None:
    """[skyhold.params] is empty (the params.toml defaults ARE skyhold), and those defaults
    give a different core from the paper's (the elements are on)."""
    data = tomllib.loads(PROFILES.read_text())
    assert data["skyhold"]["params"] == {}
    table = load_params()
    assert any(table[k].default != v for k, v in paper_params().items())
    assert scenario({}) != GOLDEN
