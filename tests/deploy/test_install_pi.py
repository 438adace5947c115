"""deploy/install-pi.sh in a Debian Bookworm container standing in for Raspberry Pi OS.

The image is the deploy tests' debootstrap Bookworm with apt's python3-numpy and
python3-opencv (what Raspberry Pi OS ships, and what picamera2 and simplejpeg are built
against). The script runs for real (staged with ``--root``: no systemd in a container) on
a clean copy of this tree; pip fetches the core dependencies as the image build does.
Afterwards numpy must still be apt's, none of the laptop or emulator packages may be
installed, the Pi's services must start their command lines, and the Moon detector must
find a synthetic Moon on apt's numpy 1.24 and OpenCV 4.6.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from .dockerenv import Docker, stage_source

pytestmark = [pytest.mark.docker, pytest.mark.timeout(2400)]

CHECK = r"""
import importlib.util, json, subprocess, sys
import numpy, cv2
out = {
    "numpy": numpy.__version__,
    "numpy_file": numpy.__file__,
    "cv2": cv2.__version__,
    "absent": [m for m in ("numba", "matplotlib", "foxglove", "mcap", "zstandard", "picamera2")
               if importlib.util.find_spec(m) is None],
}
# the detector on apt's numpy and OpenCV: a synthetic Moon at a known sub-pixel centre
from skyhold.vision_pi.synthetic_sky import SkyScene, render
from skyhold.vision_pi.detector import detect
d = detect(render(SkyScene(u=300.3, v=200.7, radius=30.0), numpy.random.default_rng(1)))
out["detect"] = [d.found, d.u, d.v]
for cmd in ("vision", "bridge", "router"):
    p = subprocess.run(["/stage/opt/skyhold/bin/skyhold", cmd, "--help"], capture_output=True,
                       text=True, timeout=120)
    out[cmd] = [p.returncode, p.stdout[:200], p.stderr[-2000:]]
print("RESULT " + json.dumps(out))
"""


def test_install_pi_keeps_apt_numpy_and_runs_the_pi_services(
    docker: Docker, pi_image: str, tmp_path: Path
) -> None:
    src = stage_source(tmp_path / "skyhold")
    (src / "check.py").write_text(CHECK)
    script = (
        "set -e; "
        "python3 -c 'import numpy; print(\"APT_NUMPY\", numpy.__version__)'; "
        "/src/deploy/install-pi.sh --root /stage --no-start vision bridge; "
        "test -f /stage/etc/systemd/system/skyhold-vision.service; "
        "test -f /stage/etc/systemd/system/skyhold-bridge.service; "
        "/stage/opt/skyhold/bin/python /src/check.py"
    )
    out = docker(
        "run", "--rm", "--network", "host", "-v", f"{src}:/src",
        "--entrypoint", "bash", pi_image, "-c", script,
        timeout=1200, check=False,
    )  # fmt: skip
    log = out.stdout[-6000:] + out.stderr[-6000:]
    assert out.returncode == 0, log
    apt_numpy = next(x for x in out.stdout.splitlines() if x.startswith("APT_NUMPY")).split()[1]
    assert apt_numpy.startswith("1.24"), apt_numpy  # Bookworm's numpy, as on the Pi
    res = json.loads(next(x for x in out.stdout.splitlines() if x.startswith("RESULT "))[7:])
    assert res["numpy"] == apt_numpy, log
    assert res["numpy_file"].startswith("/usr/lib/python3/dist-packages/"), res["numpy_file"]
    assert res["cv2"].startswith("4.6"), res["cv2"]  # apt's python3-opencv
    assert set(res["absent"]) >= {"numba", "matplotlib", "foxglove", "mcap", "zstandard"}, res
    found, u, v = res["detect"]
    assert found and abs(u - 300.3) < 0.1 and abs(v - 200.7) < 0.1, res["detect"]
    for cmd in ("vision", "bridge", "router"):
        rc, stdout, stderr = res[cmd]
        assert rc == 0 and stdout.startswith(f"usage: skyhold {cmd}"), (cmd, stdout, stderr)
