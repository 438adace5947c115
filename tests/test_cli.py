"""The `skyhold` command and `python -m skyhold.<service>` as real processes."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import logging
import math
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from skyhold import __version__, cli_args
from skyhold.cli import SUBCOMMANDS, main


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(args, capture_output=True, text=True, timeout=60, check=False)


def test_version() -> None:
    out = run(sys.executable, "-m", "skyhold", "--version")
    assert out.returncode == 0
    assert out.stdout.strip() == f"skyhold {__version__}"


def test_help_lists_every_command_and_unknown_is_an_error() -> None:
    out = run(sys.executable, "-m", "skyhold", "--help")
    assert out.returncode == 0
    for name in SUBCOMMANDS:
        assert name in out.stdout
    bad = run(sys.executable, "-m", "skyhold", "warp-drive")
    assert bad.returncode == 2 and "unknown command" in bad.stderr


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_every_subcommand_has_help(name: str) -> None:
    out = run(sys.executable, "-m", "skyhold", name, "--help")
    assert out.returncode == 0, out.stderr
    assert "usage:" in out.stdout.lower()


@pytest.mark.parametrize("service", ["vision_pi", "mcu_bridge", "supervisor", "plant_emulator"])
def test_services_run_as_modules(service: str) -> None:
    out = run(sys.executable, "-m", f"skyhold.{service}", "--help")
    assert out.returncode == 0, out.stderr
    assert "usage:" in out.stdout.lower()


# --- one language for the command line (issue #15 item 3) --------------------------------

#: option spellings that were renamed: each may appear only as a hidden, deprecated alias
OLD_SPELLINGS = ("--seconds", "--rate", "--log-level", "--summary-json")
#: the Zenoh session modes: the only meaning of --mode
ZENOH_MODES = {"peer", "client", "router"}
#: parsers still to be renamed by another helper of the same session ("prof": sim
#: --seconds -> --duration and sim bmi --mode -> --fw-mode): strict, so the merge of
#: that rename turns these into failures to delete
PENDING: dict[tuple[str, ...], str] = {}


def _top_parsers() -> dict[str, argparse.ArgumentParser]:
    from skyhold import router
    from skyhold.mcu_bridge import cli as bridge_cli
    from skyhold.plant_emulator import cli as emulator_cli
    from skyhold.plant_emulator import serve_cli, sim_cli
    from skyhold.supervisor import cli as supervisor_cli
    from skyhold.supervisor import demo
    from skyhold.vision_pi import cli as vision_cli

    return {
        "demo": demo.build_parser(),
        "emulator": emulator_cli._parser(),
        "emulator serve": serve_cli.parser(),  # `emulator serve` hands its argv on
        "sim": sim_cli._parser(),
        "bridge": bridge_cli.parser(),
        "vision": vision_cli.run_parser(),
        "vision detect": vision_cli.detect_parser(),  # `vision detect` is dispatched by hand
        "supervisor": supervisor_cli.build_parser(),
        "router": router.build_parser(),
    }


def _walk(
    path: tuple[str, ...], parser: argparse.ArgumentParser
) -> Iterator[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _walk((*path, name), sub)


def _every_parser() -> list[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    out: dict[tuple[str, ...], argparse.ArgumentParser] = {}
    for name, top in _top_parsers().items():
        for path, parser in _walk(tuple(name.split()), top):
            out[path] = parser  # the real `emulator serve` parser replaces the stub
    return sorted(out.items())


EVERY_PARSER = _every_parser()


def test_the_walk_finds_every_command() -> None:
    paths = {" ".join(p) for p, _ in EVERY_PARSER}
    assert set(SUBCOMMANDS) <= paths
    for expected in ("sim paper", "sim ablation", "supervisor param save", "emulator serve",
                     "supervisor calibrate", "vision detect", "supervisor analyze"):  # fmt: skip
        assert expected in paths
    assert len(paths) >= 30, sorted(paths)


def _pending(path: tuple[str, ...]) -> list[pytest.MarkDecorator]:
    if path not in PENDING:
        return []
    return [pytest.mark.xfail(reason=PENDING[path], strict=True)]


def _visible(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in parser._actions if a.help != argparse.SUPPRESS]


def _options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {s: a for a in _visible(parser) for s in a.option_strings}


def _help_text(path: tuple[str, ...]) -> str:
    """``skyhold PATH --help`` in this process (the real dispatch), its stdout."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([*path, "--help"])
        except SystemExit as exc:
            code = int(exc.code or 0)
    assert code == 0, err.getvalue()
    return out.getvalue()


@pytest.mark.parametrize(
    ("path", "parser"),
    [pytest.param(p, parser, id=" ".join(p), marks=_pending(p)) for p, parser in EVERY_PARSER],
)
def test_every_command_speaks_the_same_language(
    path: tuple[str, ...], parser: argparse.ArgumentParser
) -> None:
    text = _help_text(path)
    assert text.lower().startswith("usage:"), text[:200]
    assert "%%" not in text, f"a literal %% in `skyhold {' '.join(path)} --help`"
    assert parser.description and parser.description.strip(), "no description"
    options = _options(parser)
    if "--json" in options:  # --json FILE, - for stdout, everywhere
        action = options["--json"]
        assert action.metavar == "FILE" and action.type is cli_args.json_target, vars(action)
        assert "- writes it to standard output" in " ".join(str(action.help).split())
    service = "--connect" in options or path[0] == "demo"
    if service:
        assert options["-v"].const == "DEBUG" and options["-q"].const == "WARNING"
        assert options["--verbose"] is options["-v"] and options["--quiet"] is options["-q"]
    if "--mode" in options:
        assert set(options["--mode"].choices or ()) <= ZENOH_MODES, "--mode is the Zenoh mode"
    for old in OLD_SPELLINGS:
        assert old not in options, f"{old}: renamed (it may stay as a hidden deprecated alias)"
        assert re.search(rf"{old}(?![\w-])", text) is None, f"{old} in the help"


def _deprecated_notes(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if ": deprecated: " in line]


def test_old_spellings_still_work_with_one_deprecation_line(capsys: Any) -> None:
    from skyhold.plant_emulator import serve_cli
    from skyhold.supervisor import cli as supervisor_cli
    from skyhold.vision_pi import cli as vision_cli

    args = serve_cli.parser().parse_args(["--rate", "500"])
    assert args.rate == 500.0
    assert len(_deprecated_notes(capsys.readouterr().err)) == 1
    st = supervisor_cli.build_parser().parse_args(["status", "--rate", "2", "--json"])
    assert st.rate_hz == 2.0 and str(st.json) == "-"
    notes = _deprecated_notes(capsys.readouterr().err)
    assert len(notes) == 2 and "--json -" in notes[1], notes
    vis = vision_cli.run_parser().parse_args(["--log-level", "debug"])
    assert cli_args.log_level(vis) == logging.DEBUG
    assert "-v" in _deprecated_notes(capsys.readouterr().err)[0]
    rec = supervisor_cli.build_parser().parse_args(["record", "--summary-json", "s.json"])
    assert str(rec.json) == "s.json"
    assert len(_deprecated_notes(capsys.readouterr().err)) == 1
    # the new spellings say nothing
    supervisor_cli.build_parser().parse_args(["status", "--rate-hz", "2", "--json", "-"])
    assert capsys.readouterr().err == ""


def _write_recording(folder: Path) -> Path:
    """A real 2 s MCAP: 500 Hz telemetry in stabilise, then track from 1 s."""
    from skyhold.supervisor.catalog import MessageCatalog
    from skyhold.supervisor.recorder import McapRecorder

    from .supervisor.factories import sample, telemetry

    rec = McapRecorder(folder, "run", MessageCatalog())
    t0 = 1_700_000_000_000_000_000
    for i in range(1000):
        stamp = t0 + i * 2_000_000
        mode = "track" if i >= 500 else "stabilise"
        tm = telemetry(i, stamp, mcu_time_us=i * 2000, mode=mode,
                       rate_by=0.3 * math.sin(2 * math.pi * 2 * i * 0.002))  # fmt: skip
        rec.write(sample("skyhold/t1/bridge/telemetry", tm, stamp + 50_000))
    rec.close()
    return folder / "run.mcap"


def test_json_dash_is_stdout_and_a_file_is_a_file(tmp_path: Path) -> None:
    """Real processes: --json - gives exactly one JSON document on stdout; --json FILE
    writes the file and keeps the text on stdout; the bare spelling still works."""
    mcap = _write_recording(tmp_path)
    dash = run(sys.executable, "-m", "skyhold", "supervisor", "analyze", str(mcap), "--json", "-")
    assert dash.returncode == 0, dash.stderr
    figures = json.loads(dash.stdout)  # the whole of stdout is the JSON
    assert figures["file"] == str(mcap) and figures["jitter"]["available"]
    assert "jitter pitch" in dash.stderr  # the text went to stderr
    out = tmp_path / "out.json"
    file = run(sys.executable, "-m", "skyhold", "supervisor", "analyze", str(mcap), "--json",
               str(out))  # fmt: skip
    assert file.returncode == 0, file.stderr
    assert json.loads(out.read_text()) == figures
    assert "jitter pitch" in file.stdout

    design = tmp_path / "design.json"
    for args, stdout_is_json in (
        (["--json", "-"], True),
        (["--json"], True),  # deprecated bare spelling
        (["--json", str(design)], False),
    ):
        res = run(sys.executable, "-m", "skyhold", "emulator", "design", *args)
        assert res.returncode == 0, res.stderr
        assert ("deprecated" in res.stderr) == (args == ["--json"]), res.stderr
        if stdout_is_json:
            assert {"rate_yaw", "rate_pitch", "track_yaw", "track_pitch"} <= set(
                json.loads(res.stdout)
            )
        else:
            assert "Tustin" in res.stdout
            assert {"rate_yaw", "rate_pitch", "track_yaw", "track_pitch"} <= set(
                json.loads(design.read_text())
            )


def test_verbosity_is_the_same_everywhere() -> None:
    from skyhold.mcu_bridge import cli as bridge_cli

    parser = bridge_cli.parser()
    assert cli_args.log_level(parser.parse_args([])) == logging.INFO
    assert cli_args.log_level(parser.parse_args(["-v"])) == logging.DEBUG
    assert cli_args.log_level(parser.parse_args(["-q"])) == logging.WARNING
    bad = run(sys.executable, "-m", "skyhold", "bridge", "-v", "-q")
    assert bad.returncode == 2 and "not allowed with" in bad.stderr


def test_demo_takes_its_unit_from_skyhold_unit(monkeypatch: pytest.MonkeyPatch) -> None:
    from skyhold.supervisor import demo

    monkeypatch.setenv("SKYHOLD_UNIT", "bench7")
    assert demo.build_parser().parse_args([]).unit == "bench7"
    assert demo.build_parser().parse_args(["--unit", "u2"]).unit == "u2"
