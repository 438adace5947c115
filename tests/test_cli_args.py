"""Bad arguments and unreadable inputs: exit 2 or 1 with one error line, never a traceback.

Real processes of the ``skyhold`` command (issue #12 item 10): every case here used to end
in a traceback, a silent exit 0 or a Rust debug string.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from skyhold import bus, cli_args


def skyhold(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "skyhold", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
        stdin=subprocess.DEVNULL,
    )


def _error_line(out: subprocess.CompletedProcess[str]) -> str:
    assert "Traceback" not in out.stderr, out.stderr
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert lines, "no error message"
    return lines[-1]


@pytest.fixture(scope="module")
def not_mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("inputs") / "notes.mcap"
    path.write_text("hello, not a recording\n")
    return path


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("sim", "step", "--seconds", "-1"), "--seconds"),
        (("sim", "bmi", "--seconds", "nan"), "finite"),
        (("vision", "detect", "--detect-sigma", "-1", "x.png"), "--detect-sigma"),
        (("demo", "--duration", "-1"), "--duration"),
        (("supervisor", "idle", "--timeout", "nan"), "finite"),
        (("supervisor", "idle", "--timeout", "-1"), "greater than 0"),
        (("router", "--listen", "bogus"), "not a Zenoh endpoint"),
        (("supervisor", "status", "--connect", "bogus"), "not a Zenoh endpoint"),
        (("emulator", "serve", "--port", "99999"), "outside 0-65535"),
        (("emulator", "serve", "--rate-hz", "0"), "greater than 0"),
        (("supervisor", "status", "--rate-hz", "0"), "greater than 0"),
        (("supervisor", "record", "--duration", "-1"), "greater than 0"),
        (("vision", "--fps", "-1"), "--fps"),
        (("vision", "--fps", "nan"), "finite"),
        (("bridge", "--ack-timeout", "inf"), "--ack-timeout"),
        (("sim", "bmi", "--freq", "0"), "--freq"),
    ],
)
def test_bad_values_exit_2_before_any_work(args: tuple[str, ...], needle: str) -> None:
    out = skyhold(*args)
    assert out.returncode == 2, (out.returncode, out.stderr)
    line = _error_line(out)
    assert needle in line, line
    assert out.stderr.strip() == line, "an error is one line (no usage dump)"
    assert line.startswith(f"skyhold {args[0]}") and line.endswith("--help)"), line
    assert ".rs:" not in out.stderr and "/root/" not in out.stderr


# --- every numeric argument of every command (session 15: `vision --fps -1` ran) ----------

#: values no numeric argument may take (``-inf`` reads as an option flag on its own)
NOT_FINITE = ("nan", "inf")


def _is_number(value: object) -> bool:
    if isinstance(value, tuple | list):
        return bool(value) and all(_is_number(v) for v in value)
    return isinstance(value, int | float) and not isinstance(value, bool)


def _number_text(action: argparse.Action) -> str | None:
    """A text ``action``'s type turns into numbers ("1", or "1,1,1" for a list), if any."""
    if action.type is None or isinstance(action, argparse._SubParsersAction):
        return None
    for probe in ("1", "1,1,1"):
        try:
            if _is_number(action.type(probe)):  # type: ignore[operator]
                return probe
        except (argparse.ArgumentTypeError, ValueError, TypeError):
            pass
    return None


def _numeric(action: argparse.Action) -> bool:
    """Whether ``action`` takes numbers."""
    return _number_text(action) is not None


def _values(action: argparse.Action, text: str) -> list[str]:
    """``text`` as many times as ``action`` takes values (at least once)."""
    nargs = action.nargs
    return [text] * (nargs if isinstance(nargs, int) else 1)


def _valid(action: argparse.Action) -> str:
    """A value ``action`` accepts: its first choice, 1 for a number, else a name."""
    if action.choices:
        return str(next(iter(action.choices)))
    number = _number_text(action)
    if number is not None:
        return number
    if action.type is cli_args.control_profile:
        return "paper"
    return "x"


def _argv(
    parser: argparse.ArgumentParser, bad: argparse.Action | None = None, text: str = ""
) -> list[str]:
    """The fewest arguments ``parser`` parses, with ``text`` as the value of ``bad``.

    Positionals (and required options) get valid values; a parser with subcommands gets
    its first one, filled the same way.
    """
    argv: list[str] = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            name, sub = next(iter(action.choices.items()))
            argv += [name, *_argv(sub)]
        elif action is bad:
            argv += [*action.option_strings[:1], *_values(action, text)]
        elif not action.option_strings and action.nargs not in ("?", "*"):
            argv += _values(action, _valid(action))
        elif action.required:
            argv += [action.option_strings[0], *_values(action, _valid(action))]
    return argv


def _every_parser() -> list[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    from tests.test_cli import EVERY_PARSER

    return EVERY_PARSER


def _name(action: argparse.Action) -> str:
    return action.option_strings[0] if action.option_strings else action.dest


NUMERIC = [
    pytest.param(parser, action, id=f"{' '.join(path)} {_name(action)}")
    for path, parser in _every_parser()
    for action in parser._actions
    if _numeric(action)
]


def test_the_walk_finds_the_numeric_arguments() -> None:
    ids = {str(p.id) for p in NUMERIC}
    for expected in ("vision --fps", "supervisor param set value", "sim bmi --pivot",
                     "emulator serve --rt-priority", "demo --seed"):  # fmt: skip
        assert expected in ids, sorted(ids)
    assert len(NUMERIC) >= 60, len(NUMERIC)


@pytest.mark.parametrize("path_parser", [p for p in _every_parser()], ids=lambda p: " ".join(p[0]))
def test_no_argument_has_a_bare_float_or_int_type(
    path_parser: tuple[tuple[str, ...], argparse.ArgumentParser],
) -> None:
    """float/int take nan, inf, -1 Hz...: every number goes through a cli_args type."""
    _, parser = path_parser
    bare = [_name(a) for a in parser._actions if a.type in (float, int)]
    assert not bare, f"bare type=float/int: {bare} (use a cli_args type)"


@pytest.mark.parametrize(("parser", "action"), NUMERIC)
def test_every_numeric_argument_refuses_nan_and_inf(
    parser: argparse.ArgumentParser,
    action: argparse.Action,
    capsys: pytest.CaptureFixture[str],
) -> None:
    parser.parse_args(_argv(parser, action, _valid(action)))  # the rest of the line is fine
    for text in NOT_FINITE:
        with pytest.raises(SystemExit) as exc:
            parser.parse_args(_argv(parser, action, text))
        err = capsys.readouterr().err
        assert exc.value.code == 2, (text, err)
        lines = [line for line in err.splitlines() if ": deprecated: " not in line]
        assert len(lines) == 1 and text in lines[0], err  # one line, naming the value


def test_the_int_types() -> None:
    assert cli_args.integer("-7") == -7
    assert cli_args.rt_priority("0") == 0 and cli_args.rt_priority("99") == 99
    for text in ("-1", "100", "1.5", "nan"):
        with pytest.raises(argparse.ArgumentTypeError):
            cli_args.rt_priority(text)
    with pytest.raises(argparse.ArgumentTypeError, match="not an integer"):
        cli_args.integer("inf")


def test_output_paths_are_checked_before_the_run(tmp_path: Path, not_mcap: Path) -> None:
    for args in (
        ("sim", "bmi", "--json", str(tmp_path)),
        ("supervisor", "analyze", str(not_mcap), "--json", str(tmp_path)),
        ("supervisor", "analyze", str(not_mcap), "--json", str(tmp_path / "no" / "x.json")),
    ):
        out = skyhold(*args)
        assert out.returncode == 2, (args, out.stderr)
        assert "--json" in _error_line(out)
    existing_file = tmp_path / "plots.png"
    existing_file.write_bytes(b"")
    out = skyhold("supervisor", "analyze", str(not_mcap), "--plots", str(existing_file))
    assert out.returncode == 2 and "not a folder" in _error_line(out)


@pytest.mark.parametrize("action", ["analyze", "replay"])
def test_a_file_that_is_not_mcap_is_refused_with_exit_1(action: str, not_mcap: Path) -> None:
    extra = ("--wait-peer", "0") if action == "replay" else ()
    out = skyhold("supervisor", action, str(not_mcap), *extra)
    assert out.returncode == 1
    assert "not an MCAP file" in _error_line(out)


@pytest.mark.parametrize("action", ["analyze", "replay"])
def test_a_directory_is_named_as_such(action: str, tmp_path: Path) -> None:
    out = skyhold("supervisor", action, str(tmp_path))
    assert out.returncode == 1
    assert "is a directory" in _error_line(out)


def test_argument_types() -> None:
    assert cli_args.positive_float("2.5") == 2.5
    for text in ("0", "-1", "nan", "inf", "x"):
        with pytest.raises(argparse.ArgumentTypeError):
            cli_args.positive_float(text)
    assert cli_args.non_negative_float("0") == 0.0
    with pytest.raises(argparse.ArgumentTypeError):
        cli_args.non_negative_float("-0.1")
    assert cli_args.positive_int("3") == 3
    with pytest.raises(argparse.ArgumentTypeError):
        cli_args.positive_int("0")
    port = cli_args.tcp_port(allow_zero=False)
    assert port("5760") == 5760
    for text in ("0", "65536", "99999", "-1", "x"):
        with pytest.raises(argparse.ArgumentTypeError):
            port(text)


def test_mcap_problem_accepts_only_mcap(tmp_path: Path, not_mcap: Path) -> None:
    good = tmp_path / "ok.mcap"
    good.write_bytes(cli_args.MCAP_MAGIC + b"rest")
    assert cli_args.mcap_problem(good) is None
    assert "not an MCAP file" in str(cli_args.mcap_problem(not_mcap))
    assert "no such file" in str(cli_args.mcap_problem(tmp_path / "missing.mcap"))
    assert "is a directory" in str(cli_args.mcap_problem(tmp_path))


def test_zenoh_errors_read_as_one_line_without_rust_locations() -> None:
    raw = (
        'Json5Err(Message { msg: "Endpoints must be of the form <protocol>/<address>: bogus '
        "at /root/.cargo/git/checkouts/zenoh-9c599d5ef3e0480e/cc83980/commons/zenoh-protocol/"
        'src/core/endpoint.rs:615.", location: Some(Location { line: 1, column: 1 }) }) at '
        "/root/.cargo/git/checkouts/zenoh/zenoh/src/api/config.rs:86."
    )
    text = bus.zenoh_error_text(RuntimeError(raw))
    assert text == "Endpoints must be of the form <protocol>/<address>: bogus"
    assert bus.check_endpoint("tcp/127.0.0.1:7447") == "tcp/127.0.0.1:7447"
    assert bus.check_endpoint("tls/router.local:7447?x=1") == "tls/router.local:7447?x=1"
    for bad in ("bogus", "tcp/", "127.0.0.1:7447", "tcp /x"):
        with pytest.raises(ValueError, match="not a Zenoh endpoint"):
            bus.check_endpoint(bad)


def test_vision_that_never_reads_a_frame_exits_1() -> None:
    out = skyhold(
        "vision", "--camera", "folder:/nonexistent", "--max-frames", "1",
        "--listen", "tcp/127.0.0.1:0",
    )  # fmt: skip
    assert out.returncode == 1, out.stderr
    assert "no frame was read" in _error_line(out)


def test_json_output_writes_a_file_or_stdout(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    target = tmp_path / "out.json"
    cli_args.json_output(target, {"a": 1.5, "nan": float("nan"), "l": [float("inf"), 2]})
    assert json.loads(target.read_text()) == {"a": 1.5, "nan": None, "l": [None, 2]}
    assert list(tmp_path.iterdir()) == [target]  # no temporary file left beside it
    cli_args.json_output(None, {"x": 1})
    cli_args.json_output(Path("-"), {"x": 1})
    assert json.loads(capsys.readouterr().out) == {"x": 1}
    # inside stdout_for_json, prints go to stderr and the JSON alone to stdout
    with cli_args.stdout_for_json(Path("-")):
        print("a table for people")
        cli_args.json_output(Path("-"), [1, 2])
    out = capsys.readouterr()
    assert json.loads(out.out) == [1, 2] and "a table for people" in out.err
    with cli_args.stdout_for_json(target):
        print("stays on stdout")
    assert capsys.readouterr().out == "stays on stdout\n"


def test_json_lines_stream_to_stdout_or_replace_a_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    target = tmp_path / "rows.jsonl"
    target.write_text("old\n")
    with cli_args.json_lines(target) as write:
        write({"i": 0})
        assert target.read_text() == "old\n"  # replaced whole, at the end
        write({"i": 1})
    assert [json.loads(x) for x in target.read_text().splitlines()] == [{"i": 0}, {"i": 1}]
    with cli_args.json_lines(Path("-")) as write:
        write({"i": 2})
        assert capsys.readouterr().out == '{"i": 2}\n'  # at once, not at the end


def test_a_bare_json_before_an_input_file_does_not_take_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    image = tmp_path / "moon.png"
    image.write_bytes(b"png")
    argv = ["--json", str(image), "--target", "moon"]
    assert cli_args.bare_json_before_inputs(argv, "p") == ["--json", "-", *argv[1:]]
    assert "deprecated" in capsys.readouterr().err
    for keep in (["--json", str(tmp_path / "new.json")], ["--json", "-"], ["--json"]):
        assert cli_args.bare_json_before_inputs(keep, "p") == keep
    existing = tmp_path / "old.json"
    existing.write_text("{}")
    assert cli_args.bare_json_before_inputs(["--json", str(existing)], "p")[1] == str(existing)


def test_vision_detect_keeps_the_old_json_spelling_without_overwriting_an_image(
    tmp_path: Path,
) -> None:
    image = tmp_path / "sky.png"
    image.write_bytes(b"\x89PNG not really")
    before = image.read_bytes()
    out = skyhold("vision", "detect", "--json", str(image))
    assert out.returncode == 1  # unreadable image, reported
    assert image.read_bytes() == before
    row = json.loads(out.stdout)
    assert row["path"] == str(image) and row["reason"] == "unreadable"
    assert "deprecated" in out.stderr
    rows = tmp_path / "rows.json"
    out = skyhold("vision", "detect", "--json", str(rows), str(image))
    assert out.returncode == 1 and "unreadable" in out.stdout  # the table on stdout
    assert json.loads(rows.read_text())["path"] == str(image)


def test_deprecated_alias_stores_into_the_new_option(capsys: pytest.CaptureFixture[str]) -> None:
    parser = cli_args.ArgumentParser(prog="t")
    parser.add_argument("--rate-hz", type=cli_args.positive_float, default=1.0)
    cli_args.deprecated_alias(
        parser, "--rate", "--rate-hz", "rate_hz", type=cli_args.positive_float
    )
    assert parser.parse_args(["--rate", "3"]).rate_hz == 3.0
    err = capsys.readouterr().err
    assert err.startswith("t: deprecated: --rate; use --rate-hz") and err.count("\n") == 1
    assert "--rate " not in parser.format_help().replace("--rate-hz", "")
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(["--rate", "0"])
    assert exc.value.code == 2
