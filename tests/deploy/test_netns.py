"""Three hosts without containers: the Pi, the bridge host and the laptop in network
namespaces, joined by veth links through a router namespace (addresses only there).

First the harness itself with plain Zenoh processes (pub on the Pi, sub on the laptop,
router in the router namespace), including a cut of the Pi's link and the recovery.
Then the real stack across the hosts: the Pi's link is cut for a few seconds while
tracking; the MCU reports TARGET_LOST and the system recovers by itself.
"""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import pytest

from .helpers import PYTHON, Proc, Procs, zclient
from .netns import Hosts
from .recording import TARGET_LOST_BIT, read_run, track_start, window

pytestmark = [pytest.mark.netns, pytest.mark.timeout(600)]

CUT_S = 4.0


def _router(hosts: Hosts, procs: Procs) -> str:
    endpoint = f"tcp/{hosts.addr('rt')}:7447"
    r = procs.start(
        hosts.argv("rt", [PYTHON, "-m", "skyhold", "router", "--listen", endpoint]), "router"
    )
    r.wait_for(lambda x: x.startswith(f"listening on {endpoint}"), 20)
    return endpoint


def _client_cfg(endpoint: str) -> list[str]:
    return [
        'mode:"client"',
        f"connect/endpoints:{json.dumps([endpoint])}",
        "connect/timeout_ms:{client: 10000}",
    ]


def test_harness_pubsub_across_hosts_survives_a_link_cut(netns_hosts: Hosts, procs: Procs) -> None:
    endpoint = _router(netns_hosts, procs)
    sub = procs.start(
        netns_hosts.argv("lap", zclient("sub", "skyhold/t/**", cfg=_client_cfg(endpoint))), "sub"
    )
    sub.wait_for(lambda x: x.startswith("READY"), 20)
    pub = procs.start(
        netns_hosts.argv(
            "pi", zclient("--period", "0.05", "put", "skyhold/t/x", "pi", cfg=_client_cfg(endpoint))
        ),
        "pub",
    )
    pub.wait_for(lambda x: x.startswith("READY"), 20)
    sub.wait_for(lambda x: x.startswith("SAMPLE skyhold/t/x pi-"), 10)
    # the Pi's loopback is its own: nothing listens on the router's port there
    time.sleep(1.0)
    netns_hosts.cut("pi")
    t_cut = time.monotonic()
    time.sleep(CUT_S)
    netns_hosts.cut("pi", up=True)
    t_up = time.monotonic()
    n_before = len(sub.matching("SAMPLE"))
    sub.wait_for(
        lambda x: x.startswith("SAMPLE") and len(sub.matching("SAMPLE")) > n_before + 20, 30
    )
    arrivals = [t for t, _ in sub.timed("SAMPLE skyhold/t/x pi-")]
    during = [t for t in arrivals if t_cut + 0.5 < t < t_up - 0.2]
    assert not during, f"{len(during)} samples crossed a downed link"
    after = [t for t in arrivals if t > t_up]
    assert after and after[0] - t_up < 20, "no recovery after the link came back"
    assert pub.popen.poll() is None and sub.popen.poll() is None


def _svc(hosts: Hosts, procs: Procs, host: str, name: str, args: list[str], endpoint: str) -> Proc:
    bus = ["--mode", "client", "--connect", endpoint]
    return procs.start(hosts.argv(host, [PYTHON, "-m", "skyhold", *args, *bus]), name)


def _command(hosts: Hosts, action: str, endpoint: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    out = None
    while time.monotonic() < deadline:
        out = subprocess.run(
            hosts.argv(
                "lap",
                [
                    PYTHON,
                    "-m",
                    "skyhold",
                    "supervisor",
                    action,
                    "--mode",
                    "client",
                    "--connect",
                    endpoint,
                    "--timeout",
                    "2",
                ],
            ),
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        if out.returncode == 0:
            return
        time.sleep(1.0)
    pytest.fail(
        f"{action} not accepted in {timeout_s} s: {out.stdout if out else ''}"
        f"{out.stderr if out else ''}"
    )


def test_stack_across_hosts_loses_and_recovers_the_target(
    netns_hosts: Hosts, procs: Procs, tmp_path: Path
) -> None:
    endpoint = _router(netns_hosts, procs)
    rec = _svc(
        netns_hosts,
        procs,
        "lap",
        "recorder",
        ["supervisor", "record", "--out", str(tmp_path), "--name", "netns"],
        endpoint,
    )
    emu = _svc(
        netns_hosts,
        procs,
        "bh",
        "emulator",
        ["emulator", "serve", "--host", "127.0.0.1", "--port", "0", "--base", "car"],
        endpoint,
    )
    line = emu.wait_for(lambda x: x.startswith("serving tcp "), 120)
    serial = line.rsplit(":", 1)[1]
    _svc(
        netns_hosts,
        procs,
        "bh",
        "bridge",
        ["bridge", "--port", f"socket://127.0.0.1:{serial}"],
        endpoint,
    )
    # a lighter camera mode: two cores run the whole stack here
    _svc(
        netns_hosts,
        procs,
        "pi",
        "vision",
        ["vision", "--camera", "synthetic", "--mode-size", "1296x972"],
        endpoint,
    )
    _command(netns_hosts, "stabilise", endpoint, 120)
    time.sleep(2.0)
    _command(netns_hosts, "track", endpoint, 60)
    time.sleep(8.0)
    t_cut = time.time()  # the recorder's log_time is its wall-clock receive time
    netns_hosts.cut("pi")
    time.sleep(CUT_S)
    netns_hosts.cut("pi", up=True)
    t_up = time.time()
    time.sleep(15.0)
    t_end = time.time()  # vision stops first below: the firmware then loses the target
    for p in reversed(procs.all[1:]):
        if p is not rec:
            p.stop()
    time.sleep(0.5)
    rec.stop(20)

    run = read_run(tmp_path / "netns.mcap")
    tel = run.of("bridge/telemetry")
    t_track = track_start(run)
    assert t_track is not None, "track never reached"

    def lost_fraction(t0: float, t1: float) -> float:
        w = window(tel, t0, t1)
        assert w, f"no telemetry between {t0 - t_cut:+.1f} and {t1 - t_cut:+.1f} s of the cut"
        return sum(1 for _, m in w if m["faults"] & TARGET_LOST_BIT) / len(w)

    # short TARGET_LOST blips happen when 2 cores run the whole stack; the cut is a block
    assert lost_fraction(t_track + 3.0, t_cut) < 0.05, "the target was lost before the cut"
    assert lost_fraction(t_cut + 1.0, t_up) > 0.95, "no TARGET_LOST while the Pi was cut off"
    assert lost_fraction(t_up + 3.0, t_end) < 0.05, "TARGET_LOST did not clear"
    recovered = window(tel, t_up + 3.0, t_end)
    assert recovered[-1][0] - t_up > 10.0, "too little recorded after the cut"
    assert not recovered[-1][1]["faults"] & TARGET_LOST_BIT
    assert all(m["mode"] == "track" for _, m in recovered), "left track after the cut"
    found_after = [t for t, m in window(run.of("vision/target"), t_up + 3.0) if m["found"]]
    assert len(found_after) > 30, "vision did not come back on the bus"
    lost_t = [t for t, m in window(tel, t_cut - 1.0, t_up + 3.0) if m["faults"] & TARGET_LOST_BIT]
    print(
        f"netns: TARGET_LOST from {lost_t[0] - t_cut:+.2f} s after the cut to "
        f"{lost_t[-1] - t_up:+.2f} s after the link came back ({CUT_S} s cut); "
        f"{len(found_after)} targets after"
    )
