"""The `skyhold` command: one subcommand per service, each also `python -m skyhold.<service>`."""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable, Sequence

from skyhold import __version__

#: subcommand -> (module with a ``main(argv) -> int``, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("skyhold.supervisor.demo", "run the whole stack on the emulator and summarise it"),
    "emulator": ("skyhold.plant_emulator.cli", "digital twin of the gimbal and its STM32 firmware"),
    "sim": ("skyhold.plant_emulator.sim_cli", "batch experiments on the emulator (no bus)"),
    "bridge": ("skyhold.mcu_bridge.cli", "serial frames <-> bus, for the STM32 or the emulator"),
    "vision": ("skyhold.vision_pi.cli", "camera -> sub-pixel Moon centre on the bus"),
    "supervisor": ("skyhold.supervisor.cli", "commands, MCAP recording, live status, analysis"),
    "router": ("skyhold.router", "a Zenoh router in-process, for hosts without zenohd"),
}

USAGE = "usage: skyhold [--version] [--help] COMMAND [ARGS...]"

#: top-level module -> the pyproject extra that installs it (the core has none of them)
EXTRA_OF: dict[str, str] = {
    "cv2": "vision",
    "numba": "emulator",
    "llvmlite": "emulator",
    "control": "emulator",
    "scipy": "emulator",
    "matplotlib": "laptop",
    "foxglove": "laptop",
    "mcap": "laptop",
    "zstandard": "laptop",
}


def _missing_extra(name: str, exc: ModuleNotFoundError) -> int | None:
    """Exit code 1 with a one-line hint if ``exc`` is an extra that is not installed."""
    top = (exc.name or "").split(".")[0]
    extra = EXTRA_OF.get(top)
    if extra is None:
        return None
    print(
        f"skyhold {name}: needs {top!r}, which is not installed: "
        f"pip install 'skyhold[{extra}]' (or '.[{extra}]' in a clone)",
        file=sys.stderr,
    )
    return 1


def _help() -> str:
    width = max(len(name) for name in SUBCOMMANDS)
    lines = [USAGE, "", "commands:"]
    lines += [f"  {name:<{width}}  {text}" for name, (_, text) in SUBCOMMANDS.items()]
    lines += ["", "Run `skyhold COMMAND --help` for the options of one command."]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Dispatch to the subcommand's ``main``; returns the process exit code."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(_help())
        return 0 if args else 2
    if args[0] == "--version":
        print(f"skyhold {__version__}")
        return 0
    name, rest = args[0], args[1:]
    if name not in SUBCOMMANDS:
        print(f"skyhold: unknown command {name!r}\n\n{_help()}", file=sys.stderr)
        return 2
    try:
        module = importlib.import_module(SUBCOMMANDS[name][0])
    except ModuleNotFoundError as exc:
        code = _missing_extra(name, exc)
        if code is None:
            raise
        return code
    entry: Callable[[list[str]], int] = module.main
    try:
        return int(entry(rest) or 0)
    except KeyboardInterrupt:
        return 130
    except Exception as exc:  # the last guard: one line, never a traceback
        if isinstance(exc, ModuleNotFoundError):  # a lazy import of an extra
            code = _missing_extra(name, exc)
            if code is not None:
                return code
        if os.environ.get("SKYHOLD_DEBUG"):
            raise
        text = " ".join(str(exc).split()) or "(no message)"
        print(
            f"skyhold {name}: internal error: {type(exc).__name__}: {text} "
            "(set SKYHOLD_DEBUG=1 for the traceback, and please report it)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
