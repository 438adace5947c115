"""Build hook: compiles the C firmware core (firmware/core) into a host shared library.

``pip install .`` and ``pip install -e .`` run ``build_ext``, which generates the parameter
table from ``schemas/params.toml`` (``firmware/tools/gen_params.py``, stdlib only) into the
build directory and compiles ``firmware/core/src/*.c``, the generated table and the host
glue ``firmware/host/sh_host.c`` into ``skyhold/plant_emulator/_skyhold_core*.so``. It is
not a CPython extension module: ``skyhold.plant_emulator.fwcore`` loads it with ctypes.
All other metadata lives in pyproject.toml.

Only the emulator runs the core. On a machine with no C compiler (a Pi that runs vision and
the bridge) the install goes on without it and prints a warning saying so; the emulator
then reports the missing library when it starts. A compiler that is present but fails on
the sources still fails the install (a broken core must not pass unnoticed), and
``SKYHOLD_REQUIRE_CORE=1`` makes a missing compiler an error too.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext
from setuptools.errors import PlatformError

HERE = Path(__file__).resolve().parent
CORE = Path("firmware") / "core"
CFLAGS = [
    "-std=c11",
    "-O2",
    "-ffp-contract=off",
    "-fno-math-errno",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-Wdouble-promotion",
]


NO_COMPILER_WARNING = """
************************************************************************************
skyhold: no C compiler found ({cc!r}): the firmware core (firmware/core) is NOT built.
Vision, the bridge, the router and the supervisor work without it; the emulator and
`skyhold sim` need it. Install a compiler (apt-get install gcc libc6-dev) and run the
pip install again to build it.
************************************************************************************
"""


def _compiler_command(build: build_ext) -> str | None:
    """The C compiler executable build_ext would run, if it can be told (else None)."""
    compiler = getattr(build, "compiler", None)
    cmd = getattr(compiler, "compiler_so", None) or getattr(compiler, "compiler", None)
    if isinstance(cmd, list) and cmd:
        return str(cmd[0])
    return None


class BuildCore(build_ext):
    """build_ext that generates the parameter table first and links no libpython symbols."""

    def _no_compiler(self, cc: str) -> None:
        if os.environ.get("SKYHOLD_REQUIRE_CORE") == "1":
            raise RuntimeError(f"SKYHOLD_REQUIRE_CORE=1 and no C compiler {cc!r} found")
        sys.stderr.write(NO_COMPILER_WARNING.format(cc=cc))
        print(NO_COMPILER_WARNING.format(cc=cc))  # pip shows the build's output with -v

    def build_extension(self, ext: Extension) -> None:
        cc = _compiler_command(self)
        if cc is not None and shutil.which(cc) is None:
            self._no_compiler(cc)
            return
        try:
            self._build_core(ext)
        except PlatformError as exc:  # e.g. Windows without MSVC: no compiler at all
            self._no_compiler(str(exc))

    def _build_core(self, ext: Extension) -> None:
        gen = Path(self.build_temp) / "sh_gen"
        gen.mkdir(parents=True, exist_ok=True)
        subprocess.run(
            [
                sys.executable,
                str(HERE / "firmware" / "tools" / "gen_params.py"),
                str(HERE / "schemas" / "params.toml"),
                str(gen),
            ],
            check=True,
        )
        ext.sources = [*ext.sources, str(gen / "sh_params_gen.c")]
        ext.include_dirs = [*ext.include_dirs, str(gen)]
        super().build_extension(ext)

    def get_export_symbols(self, ext: Extension) -> list[str]:
        return []  # a plain C library: no PyInit_ symbol


core = Extension(
    "skyhold.plant_emulator._skyhold_core",
    sources=[
        str(CORE / "src" / "sh_math.c"),
        str(CORE / "src" / "sh_proto.c"),
        str(CORE / "src" / "sh_core.c"),
        str(Path("firmware") / "host" / "sh_host.c"),
    ],
    include_dirs=[str(CORE / "include"), str(CORE / "src")],
    extra_compile_args=CFLAGS,
    language="c",
)

setup(ext_modules=[core], cmdclass={"build_ext": BuildCore})
