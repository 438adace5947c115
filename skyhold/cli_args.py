"""Argument types and input-file checks shared by every ``skyhold`` command line.

The convention (README): a bad argument is one line on stderr and exit 2 (argparse's own
``error``), a runtime failure exit 1, no answer exit 3. The types here make argparse refuse
a bad value before any work starts, instead of a traceback after it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, NoReturn, TextIO

#: The first bytes of every MCAP file (MCAP specification, "Magic").
MCAP_MAGIC = b"\x89MCAP0\r\n"


class ArgumentParser(argparse.ArgumentParser):
    """argparse with the project's error convention: one line on stderr, exit 2.

    argparse prints the whole usage before its error; here the error names the command
    and points at ``--help`` instead. Subparsers inherit the class.
    """

    def error(self, message: str) -> NoReturn:
        text = " ".join(message.split())
        sys.stderr.write(f"{self.prog}: error: {text} (see {self.prog} --help)\n")
        raise SystemExit(2)


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def finite_float(text: str) -> float:
    """Any finite number."""
    return _number(text)


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = _number(text)
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f"{text!r} must be greater than 0")
    return value


def non_negative_float(text: str) -> float:
    """A finite number >= 0."""
    value = _number(text)
    if value < 0.0:
        raise argparse.ArgumentTypeError(f"{text!r} must not be negative")
    return value


def control_profile(text: str) -> str:
    """``--profile``: the name of a control profile of ``schemas/profiles.toml``."""
    from skyhold.schemas.profiles import ProfileError, load_profile

    try:
        load_profile(text)
    except ProfileError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def add_profile_argument(
    parser: argparse.ArgumentParser,
    help: str,
    *,
    positional: bool = False,
    type: Callable[[str], str] = control_profile,
) -> None:
    """The control-profile argument (``--profile``, default the firmware's own, or a
    positional ``profile``), checked against ``schemas/profiles.toml``. ``type``: a
    stricter check of the same names (it must accept every profile)."""
    from skyhold.schemas.profiles import DEFAULT_PROFILE

    if positional:
        parser.add_argument(
            "profile", type=type, metavar="PROFILE", help=f"{help}: paper or skyhold"
        )
        return
    parser.add_argument(
        "--profile",
        type=type,
        default=DEFAULT_PROFILE,
        metavar="paper|skyhold",
        help=f"{help} (default: %(default)s)",
    )


def positive_int(text: str) -> int:
    """An integer >= 1."""
    value = integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be at least 1")
    return value


def integer(text: str) -> int:
    """Any integer (a seed, say): ``type=int`` with the project's error text."""
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def int_range(low: int, high: int) -> Callable[[str], int]:
    """An integer in ``low..high`` (both included), e.g. a SCHED_FIFO priority 0-99."""

    def parse(text: str) -> int:
        value = integer(text)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{value} is outside {low}-{high}")
        return value

    parse.__name__ = f"int_range_{low}_{high}"
    parse.__doc__ = f"An integer in {low}..{high}."
    return parse


#: ``--rt-priority``: a SCHED_FIFO priority 1-99, or 0 for normal scheduling
rt_priority = int_range(0, 99)


def tcp_port(allow_zero: bool = True) -> Callable[[str], int]:
    """A TCP port number (0 = any free port, when ``allow_zero``)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
        low = 0 if allow_zero else 1
        if not low <= value <= 65535:
            raise argparse.ArgumentTypeError(f"port {value} is outside {low}-65535")
        return value

    return parse


def output_file(text: str) -> Path:
    """A file to write: not a directory, in a folder that exists (``-`` passes through)."""
    path = Path(text)
    if text == "-":
        return path
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a directory; give a file name")
    parent = path.parent
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"folder {parent} does not exist")
    return path


def output_dir(text: str) -> Path:
    """A folder to write into: an existing folder, or a path that can be created."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} exists and is not a folder")
    return path


def mcap_problem(path: Path) -> str | None:
    """Why ``path`` cannot be read as an MCAP recording, or None if it looks like one."""
    if path.is_dir():
        return f"{path} is a directory, not an MCAP file"
    if not path.exists():
        return f"no such file {path}"
    try:
        with open(path, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
    except OSError as exc:
        return f"cannot read {path}: {exc.strerror or exc}"
    if head != MCAP_MAGIC:
        return f"{path} is not an MCAP file (it does not start with the MCAP magic bytes)"
    return None


# --- one language for every command: --json FILE|-, -v/-q, deprecated spellings ---------

#: The target of ``--json`` that means standard output.
STDOUT = "-"
#: Suffixes a ``--json`` file may have without being mistaken for an input file.
_JSON_SUFFIXES = (".json", ".jsonl", ".ndjson")


def deprecation(prog: str, text: str) -> None:
    """One deprecation line on stderr: ``prog: deprecated: text``."""
    sys.stderr.write(f"{prog}: deprecated: {text} (the old spelling goes in the next release)\n")


def json_target(text: str) -> Path:
    """``--json`` value: ``-`` (standard output) or a file to write (see :func:`output_file`)."""
    return output_file(text)


class _BareJson(argparse.Action):
    """``--json`` with an optional value: bare ``--json`` is the deprecated spelling of ``-``."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        if values is None:
            deprecation(parser.prog, "a bare --json; write --json - for standard output")
            values = Path(STDOUT)
        setattr(namespace, self.dest, values)


def add_json_argument(parser: argparse.ArgumentParser, what: str, *, bare: bool = False) -> None:
    """``--json FILE``: write ``what`` as JSON to FILE, ``-`` for standard output.

    ``bare``: the command used to print JSON on stdout with a bare ``--json``; that
    spelling keeps working for one release (``-``, with a deprecation line on stderr).
    """
    kwargs: dict[str, Any] = {"nargs": "?", "action": _BareJson} if bare else {}
    parser.add_argument(
        "--json",
        type=json_target,
        metavar="FILE",
        help=f"write {what} as JSON to FILE; - writes it to standard output"
        + (" (a bare --json, deprecated, means -)" if bare else ""),
        **kwargs,
    )


def bare_json_before_inputs(argv: Sequence[str], prog: str) -> list[str]:
    """``argv`` with a ``-`` after a bare ``--json`` that is followed by an input file.

    For commands whose positional arguments are input files (``vision detect``): the old
    ``--json IMAGE...`` must not take the first image as the JSON file (and overwrite it).
    An existing file without a JSON suffix right after ``--json`` is read as an input.
    """
    out = list(argv)
    for i, word in enumerate(out[:-1]):
        nxt = out[i + 1]
        if word == "--json" and Path(nxt).is_file() and not nxt.lower().endswith(_JSON_SUFFIXES):
            deprecation(prog, "a bare --json; write --json - for standard output")
            out.insert(i + 1, STDOUT)
            break
    return out


def is_stdout(target: Path | str | None) -> bool:
    """Whether a ``--json`` target is standard output."""
    return target is not None and str(target) == STDOUT


def finite_json(obj: Any) -> Any:
    """``obj`` with every NaN or infinity replaced by None (strict JSON has neither)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite_json(v) for v in obj]
    return obj


def json_text(obj: Any, *, indent: int | None = 2) -> str:
    """``obj`` as strict JSON text: a NaN or infinity (no figure) becomes null."""
    return json.dumps(finite_json(obj), indent=indent, allow_nan=False)


_real_stdout: list[TextIO] = []


def json_output(target: Path | str | None, obj: Any, *, indent: int | None = 2) -> None:
    """Write ``obj`` as JSON to ``target``: nothing for None, standard output for ``-``.

    A file is replaced whole (written beside it, then renamed), so a reader never sees
    half of it. Standard output is the real one even inside :func:`stdout_for_json`.
    """
    if target is None:
        return
    text = json_text(obj, indent=indent) + "\n"
    if is_stdout(target):
        stream = _real_stdout[-1] if _real_stdout else sys.stdout
        stream.write(text)
        stream.flush()
        return
    path = Path(target)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


@contextlib.contextmanager
def json_lines(target: Path | str | None) -> Iterator[Callable[[Any], None]]:
    """A writer of JSON lines (one object a line) to ``target``, as :func:`json_output`.

    Standard output gets each line at once (flushed); a file is written beside its
    place and renamed over it when the block ends, also after an error.
    """
    if target is None:
        yield lambda _obj: None
        return
    if is_stdout(target):
        stream = _real_stdout[-1] if _real_stdout else sys.stdout

        def to_stdout(obj: Any) -> None:
            stream.write(json_text(obj, indent=None) + "\n")
            stream.flush()

        yield to_stdout
        return
    path = Path(target)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:

        def to_file(obj: Any) -> None:
            fh.write(json_text(obj, indent=None) + "\n")

        try:
            yield to_file
        finally:
            fh.close()
            os.replace(tmp, path)


@contextlib.contextmanager
def stdout_for_json(target: Path | str | None) -> Iterator[None]:
    """With ``--json -``, send every other print to stderr so stdout is JSON only."""
    if not is_stdout(target):
        yield
        return
    _real_stdout.append(sys.stdout)
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        _real_stdout.pop()


def text_stream(target: Path | str | None) -> TextIO:
    """Where a command's human-readable text goes: stderr when stdout carries the JSON."""
    return sys.stderr if is_stdout(target) else sys.stdout


#: Log level of every command: INFO by default, DEBUG with -v, WARNING with -q.
LOG_FORMAT = "%(asctime)s %(name)s %(levelname)s %(message)s"
_LEVELS = {"DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL"}


class _LogLevel(argparse.Action):
    """Deprecated ``--log-level LEVEL`` (vision): maps onto the -v/-q level."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        level = str(values).upper()
        if level not in _LEVELS:
            parser.error(f"--log-level: {values!r} is not one of {', '.join(sorted(_LEVELS))}")
        deprecation(parser.prog, "--log-level; use -v (DEBUG) or -q (WARNING)")
        namespace.log_level = level


def add_verbosity(parser: argparse.ArgumentParser, *, log_level_alias: bool = False) -> None:
    """``-v/--verbose`` (DEBUG) and ``-q/--quiet`` (WARNING); the default is INFO.

    ``log_level_alias``: also accept the deprecated ``--log-level LEVEL`` (hidden).
    """
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "-v",
        "--verbose",
        dest="log_level",
        action="store_const",
        const="DEBUG",
        help="log at DEBUG level (default: INFO)",
    )
    group.add_argument(
        "-q",
        "--quiet",
        dest="log_level",
        action="store_const",
        const="WARNING",
        help="log warnings and errors only (default: INFO)",
    )
    if log_level_alias:
        parser.add_argument("--log-level", action=_LogLevel, help=argparse.SUPPRESS)
    parser.set_defaults(log_level="INFO")


def log_level(args: argparse.Namespace) -> int:
    """The logging level the parsed -v/-q flags ask for (INFO without either)."""
    level: int = getattr(logging, str(getattr(args, "log_level", None) or "INFO"))
    return level


def setup_logging(args: argparse.Namespace) -> None:
    """Configure the root logger from -v/-q: one format for every command, on stderr."""
    logging.basicConfig(level=log_level(args), format=LOG_FORMAT)


class _Deprecated(argparse.Action):
    """An old option spelling: stores into the new option's ``dest``, with a note."""

    def __init__(self, *args: Any, new: str, **kwargs: Any) -> None:
        self.new = new
        super().__init__(*args, **kwargs)

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        deprecation(parser.prog, f"{option_string}; use {self.new}")
        setattr(namespace, self.dest, values)


def deprecated_alias(
    parser: argparse.ArgumentParser, old: str, new: str, dest: str, **kwargs: Any
) -> None:
    """Accept ``old`` as a hidden, deprecated spelling of ``new`` (same ``dest``, type...).

    E.g. ``deprecated_alias(ap, "--rate", "--rate-hz", "rate_hz", type=positive_float)``.
    """
    parser.add_argument(
        old, dest=dest, action=_Deprecated, new=new, help=argparse.SUPPRESS, **kwargs
    )
