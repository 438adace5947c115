"""`skyhold emulator serve --profile`: the profile's parameters are set in the core at start
(read back through the core, and over the serial link from a real process)."""

from __future__ import annotations

import contextlib
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from skyhold.plant_emulator import serve_cli
from skyhold.plant_emulator.base_motion import Still
from skyhold.plant_emulator.twin import Twin
from skyhold.schemas.params import load_params
from skyhold.schemas.profiles import load_profile, parse_profiles
from skyhold.schemas.serial_protocol import FrameDecoder, FrameEncoder, ParamGet, ParamValue, Side

pytestmark = pytest.mark.timeout(60)

PROFILES = """
[paper]
description = "reference"
[paper.params]
[paper.camera]
source = "preset"
[skyhold]
description = "test profile"
[skyhold.params]
duty_slew_per_s = 500.0
track_yaw_kp = 3.5
[skyhold.camera]
source = "preset"
"""


def test_the_profile_params_are_set_in_the_core_over_a_saved_page(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    test_profiles = parse_profiles(PROFILES, "test.toml")
    monkeypatch.setattr(serve_cli, "load_profile", lambda name: test_profiles[name])
    args = serve_cli.parser().parse_args(["--profile", "skyhold", "--no-bus"])
    assert args.profile == "skyhold"
    page_twin = Twin(firmware_params={"track_yaw_kp": 9.0, "pos_kp": 7.0})
    page = page_twin.fw.page_image()
    twin = serve_cli.twin_from_args(args, Still(), (0.0, 0.0), page)
    assert twin.fw.param("duty_slew_per_s") == 500.0
    assert twin.fw.param("track_yaw_kp") == 3.5  # the profile wins over the page ...
    assert twin.fw.param("pos_kp") == 7.0  # ... the page keeps what the profile omits
    assert twin.fw.param("telemetry_divider") == 2.0  # --telemetry-hz still applies
    plain = serve_cli.twin_from_args(
        serve_cli.parser().parse_args(["--profile", "paper"]), Still(), (0.0, 0.0), None
    )
    assert plain.fw.param("duty_slew_per_s") == load_params()["duty_slew_per_s"].default


def _param_values(port: int, names: list[str], timeout_s: float) -> dict[str, float]:
    table = load_params()
    enc, dec = FrameEncoder(), FrameDecoder(Side.HOST)
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            sock = socket.create_connection(("127.0.0.1", port), timeout=1.0)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)
    got: dict[int, float] = {}
    with sock:
        sock.sendall(b"".join(enc.encode(ParamGet(i, table[n].id)) for i, n in enumerate(names)))
        sock.settimeout(0.2)
        while len(got) < len(names) and time.monotonic() < deadline:
            with contextlib.suppress(TimeoutError):
                for f in dec.feed(sock.recv(65536)):
                    if isinstance(f.message, ParamValue):
                        got[f.message.request_id] = f.message.value
    return {names[i]: v for i, v in got.items()}


def test_a_served_profile_reads_back_over_the_serial_link(tmp_path: Path) -> None:
    """A real emulator process with --profile paper: every parameter the paper profile
    sets (over the defaults) reads back over TCP as the profile's value."""
    from skyhold.ports import free_port

    port = free_port()
    log = tmp_path / "emu.log"
    paper = load_profile("paper")
    expected = paper.firmware_params()
    names = sorted({*paper.params, "track_yaw_kp", "rate_pitch_kp", "duty_slew_per_s"})
    with open(log, "w") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", "skyhold", "emulator", "serve", "--no-bus",
             "--port", str(port), "--profile", "paper", "--duration", "20"],
            stdout=fh,
            stderr=subprocess.STDOUT,
        )  # fmt: skip
    try:
        values = _param_values(port, names, 30.0)
    finally:
        proc.terminate()
        proc.wait(10)
    assert set(values) == set(names), log.read_text()
    for n in names:
        assert values[n] == pytest.approx(expected[n], rel=1e-6), n  # float32 on the wire
    assert f"profile paper: {len(paper.params)} firmware parameter(s) set" in log.read_text()


def test_a_bad_profile_exits_2_with_one_line() -> None:
    res = subprocess.run(
        [sys.executable, "-m", "skyhold", "emulator", "serve", "--no-bus", "--profile", "fast"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        "skyhold emulator serve: error: argument --profile: unknown profile 'fast'; choose "
        "one of paper, skyhold (see skyhold emulator serve --help)"
    ]
