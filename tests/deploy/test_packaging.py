"""Packaging: the sdist and the wheel hold every subpackage, the Pi's services need no
laptop or emulator package, the install works without a C compiler, and a checkout
without symlinks runs.

Real builds (``setuptools.build_meta`` in a child process, as pip runs it) and real
processes; nothing is downloaded (``--no-build-isolation``, ``--no-deps``).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest

from .dockerenv import stage_context
from .helpers import REPO, run

PY = sys.executable
SUBPACKAGES = ("schemas", "vision_pi", "mcu_bridge", "supervisor", "plant_emulator")
#: what only the laptop (supervisor) and the emulator import: never needed on a Pi
LAPTOP_AND_EMULATOR = ("matplotlib", "numba", "llvmlite", "foxglove", "mcap", "zstandard")
#: the laptop's own modules under skyhold/ (imported lazily by the commands that plot)
#: modules only the laptop/emulator extras use, or an optional accelerator whose user
#: falls back without it (the detector's numba edge search: detector.COMPILED_SEARCH;
#: its limb circles: circle_fit._COMPILED; the disc refine's circle and terminator
#: test: disc_refine._CIRCLE, _DEFICIT)
LAPTOP_MODULES = (
    "skyhold.plot_style",
    "skyhold.vision_pi.step_ramp_kernel",
    "skyhold.vision_pi.circle_fit_kernel",
    "skyhold.vision_pi.disc_refine_kernel",
)

#: a child that makes LAPTOP_AND_EMULATOR unimportable, then runs the given code
BLOCKED = f"""
import importlib.abc, sys
BLOCK = {LAPTOP_AND_EMULATOR!r}
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.split(".")[0] in BLOCK:
            raise ModuleNotFoundError(f"No module named {{name!r}} (blocked)", name=name)
        return None
sys.meta_path.insert(0, Block())
"""


def _blocked(code: str, cwd: Path = REPO) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [PY, "-c", BLOCKED + code], cwd=cwd, capture_output=True, text=True, timeout=120
    )


@pytest.mark.timeout(150)
@pytest.mark.parametrize("command", ["vision", "bridge", "router"])
def test_pi_commands_run_without_laptop_or_emulator_packages(command: str) -> None:
    out = _blocked(f"from skyhold.cli import main; sys.exit(main([{command!r}, '--help']))")
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith(f"usage: skyhold {command}"), out.stdout


@pytest.mark.timeout(150)
def test_every_module_of_the_pi_services_imports_without_them() -> None:
    """skyhold/*, schemas, vision_pi and mcu_bridge: all modules, not only the CLIs."""
    out = _blocked(
        f"LAPTOP = {LAPTOP_MODULES!r}\n"
        """
import importlib, pkgutil
import skyhold
done, bad = [], []
for pkg in ("skyhold", "skyhold.schemas", "skyhold.vision_pi", "skyhold.mcu_bridge"):
    p = importlib.import_module(pkg)
    for mi in pkgutil.iter_modules(p.__path__, pkg + "."):
        leaf = mi.name.rsplit(".", 1)[1]
        if leaf == "__main__" or (pkg == "skyhold" and mi.ispkg) or mi.name in LAPTOP:
            continue
        try:
            importlib.import_module(mi.name)
            done.append(mi.name)
        except Exception as exc:
            bad.append(f"{mi.name}: {exc!r}")
print(len(done)); [print(b) for b in bad]
"""
    )
    assert out.returncode == 0, out.stderr
    count, *bad = out.stdout.splitlines()
    assert bad == [], bad
    assert int(count) >= 25, out.stdout  # the walk really found the modules


@pytest.mark.timeout(150)
def test_the_detector_falls_back_to_numpy_without_numba() -> None:
    """On a Pi with no numba (no 32-bit ARM wheels) the detector finds a Moon all the same,
    on its numpy edge search and limb circles."""
    out = _blocked(
        """
import numpy as np
from skyhold.vision_pi import circle_fit, detector
from skyhold.vision_pi.synthetic_sky import SkyScene, render
assert detector.COMPILED_SEARCH is None
assert circle_fit._COMPILED is None and circle_fit._KERNELS is None
scene = SkyScene(u=300.3, v=250.7, radius=40.0, phase_angle=1.2)  # gibbous: the limb fit
d = detector.detect(render(scene, np.random.default_rng(1)))
assert d.found and abs(d.u - 300.3) < 0.3 and abs(d.v - 250.7) < 0.3, d
print("ok")
"""
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


@pytest.mark.timeout(150)
def test_the_block_really_blocks() -> None:
    """The check above would pass vacuously if the hook blocked nothing."""
    out = _blocked("import matplotlib")
    assert out.returncode == 1 and "blocked" in out.stderr, out.stderr


def _build(kind: str, src: Path, dest: Path, env: dict[str, str] | None = None) -> Path:
    """``build_meta.build_<kind>`` run in ``src`` as pip does it; the file it made."""
    dest.mkdir(parents=True, exist_ok=True)
    code = f"from setuptools import build_meta as b; print(b.build_{kind}({str(dest)!r}))"
    out = run([PY, "-c", code], timeout=600, env=env, cwd=src)
    return dest / out.stdout.strip().splitlines()[-1]


@pytest.mark.timeout(900)
def test_sdist_to_wheel_to_install_imports_every_subpackage(tmp_path: Path) -> None:
    """The sdist builds a wheel (so MANIFEST.in ships what the build needs) whose install,
    outside the repository, holds every subpackage, its data and the compiled core."""
    sdist = _build("sdist", stage_context(tmp_path / "clone"), tmp_path / "dist")
    with tarfile.open(sdist) as tf:
        tf.extractall(tmp_path / "unpacked", filter="data")
    (tree,) = (tmp_path / "unpacked").iterdir()
    wheel = _build("wheel", tree, tmp_path / "wheels")
    names = zipfile.ZipFile(wheel).namelist()
    for sub in SUBPACKAGES:
        assert f"skyhold/{sub}/__init__.py" in names, sub
    assert "skyhold/schemas/params.toml" in names
    assert any(n.startswith("skyhold/schemas/json/") for n in names)
    assert any(n.startswith("skyhold/plant_emulator/presets/") for n in names)
    assert any(n.startswith("skyhold/plant_emulator/_skyhold_core") for n in names)
    target = tmp_path / "site"
    run([PY, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target), str(wheel)],
        timeout=300)  # fmt: skip
    away = tmp_path / "elsewhere"
    away.mkdir()
    code = (
        "import importlib, skyhold\n"
        f"for s in {SUBPACKAGES!r}:\n"
        "    m = importlib.import_module('skyhold.' + s)\n"
        f"    assert m.__file__.startswith({str(target)!r}), m.__file__\n"
        "import skyhold.vision_pi.detector, skyhold.mcu_bridge.service, skyhold.supervisor.cli\n"
        "from skyhold.plant_emulator.fwcore import FirmwareCore; FirmwareCore()\n"
        "print('ok', skyhold.__file__)"
    )
    env = {"PYTHONPATH": str(target)}
    out = run([PY, "-c", code], timeout=120, env=env, cwd=away)
    assert out.stdout.startswith(f"ok {target}"), out.stdout
    out = run([PY, "-m", "skyhold", "vision", "--help"], timeout=120, env=env, cwd=away)
    assert out.stdout.startswith("usage: skyhold vision")


@pytest.mark.timeout(600)
def test_install_without_a_c_compiler_succeeds_without_the_core(tmp_path: Path) -> None:
    """No compiler: the wheel still builds (no core in it) and says why; vision runs."""
    env = {"CC": str(tmp_path / "no-such-cc"), "SKYHOLD_REQUIRE_CORE": ""}
    clone = stage_context(tmp_path / "clone")  # no build/ or .so left from other builds
    code = f"from setuptools import build_meta as b; print(b.build_wheel({str(tmp_path)!r}))"
    out = run([PY, "-c", code], timeout=600, env=env, cwd=clone)
    assert "no C compiler found" in out.stdout + out.stderr
    wheel = tmp_path / out.stdout.strip().splitlines()[-1]
    names = zipfile.ZipFile(wheel).namelist()
    assert not any("_skyhold_core" in n for n in names), names
    assert "skyhold/vision_pi/cli.py" in names
    env_req = dict(env, SKYHOLD_REQUIRE_CORE="1")
    failed = run([PY, "-c", code], timeout=600, env=env_req, cwd=clone, check=False)
    assert failed.returncode != 0 and "SKYHOLD_REQUIRE_CORE" in failed.stderr


@pytest.mark.timeout(300)
def test_a_checkout_without_symlinks_runs(tmp_path: Path) -> None:
    """As Git writes links where it cannot make them (Windows, core.symlinks=false) and as
    a zip archive unpacks: each link is a small file holding its target. `python -m
    skyhold` and the imports still work, from the real folders."""
    tree = tmp_path / "checkout"
    tree.mkdir()
    for name in ("pyproject.toml", "skyhold", "schemas", "services"):
        src = REPO / name
        if src.is_dir():
            shutil.copytree(src, tree / name, symlinks=True,
                            ignore=shutil.ignore_patterns("__pycache__", "*.so"))  # fmt: skip
        else:
            shutil.copy2(src, tree / name)
    links = [p for p in (tree / "skyhold").iterdir() if p.is_symlink()]
    for link in links:
        target = os.readlink(link)
        link.unlink()
        link.write_text(target)
    assert {p.name for p in links} == set(SUBPACKAGES)
    code = (
        "import skyhold.vision_pi.detector as d, skyhold.schemas.keys as k, "
        "skyhold.mcu_bridge.bridge as b\n"
        "print(d.__file__); print(k.__file__); print(b.__file__)"
    )
    out = run([PY, "-c", code], timeout=120, cwd=tree)
    files = out.stdout.split()
    assert files == [
        str(tree / "services" / "vision_pi" / "detector.py"),
        str(tree / "schemas" / "keys.py"),
        str(tree / "services" / "mcu_bridge" / "bridge.py"),
    ]
    out = run([PY, "-m", "skyhold", "bridge", "--help"], timeout=120, cwd=tree)
    assert out.stdout.startswith("usage: skyhold bridge")


@pytest.mark.timeout(150)
@pytest.mark.parametrize(
    ("argv", "extra"),
    [(["sim", "step"], "emulator"), (["supervisor", "live", "--port", "0"], "laptop")],
)
def test_a_command_whose_extra_is_missing_says_which_to_install(
    argv: list[str], extra: str
) -> None:
    out = _blocked(f"from skyhold.cli import main; sys.exit(main({argv!r}))")
    assert out.returncode == 1, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and f"pip install 'skyhold[{extra}]'" in lines[0], out.stderr
    assert lines[0].startswith(f"skyhold {argv[0]}: needs ")
