"""Commands through a real Zenoh query to a stand-in bridge queryable."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import pytest

from skyhold.schemas import keys
from skyhold.schemas import messages as m
from skyhold.supervisor import cli, commands

BRIDGE = keys.Role(service="bridge", serves=(keys.BRIDGE_COMMAND,))


def _ack(cmd: Any, accepted: bool = True, reason: str = "ok", **kw: Any) -> m.CommandAck:
    return m.CommandAck(
        stamp_ns=m.now_ns(),
        command=type(cmd).__struct_config__.tag,
        accepted=accepted,
        reason=reason,  # type: ignore[arg-type]
        reason_code=m.ACK_REASON_CODES[reason],
        message=kw.pop("message", ""),
        **kw,
    )


def _bridge(bus_factory: Any, endpoint: str, handler: Any) -> list[Any]:
    seen: list[Any] = []

    def on_command(req: Any) -> m.CommandAck:
        seen.append(req)
        return handler(req)  # type: ignore[no-any-return]

    b = bus_factory.open(BRIDGE, listen=endpoint)
    b.serve(keys.BRIDGE_COMMAND, on_command)
    return seen


def test_mode_command_accepted(bus_factory: Any, endpoint: str, capsys: Any) -> None:
    seen = _bridge(bus_factory, endpoint, _ack)
    rc = cli.main(["track", "--unit", "t1", "--connect", endpoint, "--json", "-"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out == {**out, "unit": "t1", "command": "set_mode", "accepted": True}
    assert isinstance(seen[0], m.SetMode) and seen[0].mode == "track"


def test_a_rejected_command_with_json_file_writes_the_record_and_says_why(
    bus_factory: Any, endpoint: str, capsys: Any, tmp_path: Path
) -> None:
    _bridge(bus_factory, endpoint, lambda cmd: _ack(cmd, False, "bad_state"))
    out = tmp_path / "ack.json"
    rc = cli.main(["calibrate", "--unit", "t1", "--connect", endpoint, "--json", str(out)])
    assert rc == commands.EXIT_REJECTED
    record = json.loads(out.read_text())
    assert record == {**record, "command": "calibrate_gyro", "accepted": False,
                      "reason": "bad_state"}  # fmt: skip
    assert "in idle only" in capsys.readouterr().err  # the text, as without --json


def test_position_in_degrees_and_reject_reason(
    bus_factory: Any, endpoint: str, capsys: Any
) -> None:
    seen = _bridge(
        bus_factory, endpoint, lambda c: _ack(c, False, "bad_state", message="motors off")
    )
    rc = cli.main(["position", "-45", "45", "--deg", "--unit", "t1", "--connect", endpoint])
    assert rc == commands.EXIT_REJECTED
    err = capsys.readouterr().err
    assert "rejected" in err and "bad_state" in err and "motors off" in err
    assert "fault is latched" in err and "supervisor idle' clears" in err  # what to do
    assert seen[0].yaw == pytest.approx(-math.pi / 4) and seen[0].pitch == pytest.approx(
        math.pi / 4
    )


def test_param_list_prints_values(bus_factory: Any, endpoint: str, capsys: Any) -> None:
    p = m.ParamInfo(name="rate_kp_yaw", value=0.8, minimum=0.0, maximum=5.0, unit="V/(rad/s)")
    _bridge(bus_factory, endpoint, lambda c: _ack(c, params=[p]))
    rc = cli.main(["param", "list", "--unit", "t1", "--connect", endpoint])
    assert rc == 0
    out = capsys.readouterr().out
    assert "rate_kp_yaw" in out and "0.8" in out


@pytest.mark.parametrize(
    "argv,message",
    [
        (["get", "nope"], "unknown parameter 'nope' (`param list`"),
        (["set", "track_yaw_decl_rad_s2", "1"], "did you mean track_yaw_decel_rad_s2"),
        (["set", "track_yaw_decel_rad_s2", "-5"], "-5: outside [0, 1000] rad/s^2"),
        (["set", "gyro_aid", "0.5"], "gyro_aid 0.5: not an integer"),
        (["set", "firmware_version", "2"], "firmware_version 2: read-only"),
    ],
)
def test_a_bad_param_name_or_value_is_refused_before_anything_is_sent(
    argv: list[str], message: str, bus_factory: Any, endpoint: str, capsys: Any
) -> None:
    """Checked against schemas/params.toml (the firmware's table): exit 2, one line, and
    the bridge that is listening sees no request."""
    seen = _bridge(bus_factory, endpoint, _ack)
    with pytest.raises(SystemExit) as exc:
        cli.main(["param", *argv, "--unit", "t1", "--connect", endpoint, "--timeout", "1"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err, err
    assert seen == []


def test_a_good_param_set_reaches_the_bridge(bus_factory: Any, endpoint: str) -> None:
    seen = _bridge(bus_factory, endpoint, _ack)
    rc = cli.main(["param", "set", "track_yaw_decel_rad_s2", "9.5", "--unit", "t1",
                   "--connect", endpoint])  # fmt: skip
    assert rc == 0
    assert isinstance(seen[0], m.ParamSetCommand)
    assert (seen[0].name, seen[0].value) == ("track_yaw_decel_rad_s2", 9.5)


def test_unknown_unit_times_out_naming_it(bus_factory: Any, endpoint: str, capsys: Any) -> None:
    _bridge(bus_factory, endpoint, _ack)  # a bridge exists, but for unit t1
    t0 = time.monotonic()
    rc = cli.main(["idle", "--unit", "ghost", "--connect", endpoint, "--timeout", "0.7"])
    elapsed = time.monotonic() - t0
    assert rc == commands.EXIT_TIMEOUT
    assert "'ghost'" in capsys.readouterr().err
    assert 0.6 < elapsed < 3.0


def test_out_of_range_setpoint_is_a_usage_error(capsys: Any) -> None:
    rc = cli.main(["rate", "10", "0", "--unit", "t1", "--connect", "tcp/127.0.0.1:9"])
    assert rc == commands.EXIT_USAGE
    assert "skyhold supervisor" in capsys.readouterr().err


def test_profile_settings_order_keeps_the_aided_gains_off_the_unaided_loop() -> None:
    """Off: the integral first, gyro aid last; on: gyro aid first, the integral last."""
    from skyhold.schemas.profiles import load_profile

    for name in ("paper", "skyhold"):
        pairs = commands.profile_settings(name)
        names = [n for n, _ in pairs]
        target = load_profile(name).firmware_params()
        assert dict(pairs) == {n: target[n] for n in names}  # this profile's values
        assert {"gyro_aid", "track_yaw_kp", "track_yaw_ki"} <= set(names)
        ki = [i for i, n in enumerate(names) if "_ki" in n]
        if target["gyro_aid"]:
            assert names[0] == "gyro_aid" and min(ki) > names.index("track_yaw_kp")
        else:
            assert names[-1] == "gyro_aid" and max(ki) < names.index("track_yaw_kp")


def test_param_apply_sets_each_parameter_and_stops_at_a_refusal(
    bus_factory: Any, endpoint: str, capsys: Any
) -> None:
    refuse = {"name": ""}

    def handler(cmd: Any) -> m.CommandAck:
        if cmd.name == refuse["name"]:
            return _ack(cmd, False, "out_of_range")
        return _ack(cmd)

    seen = _bridge(bus_factory, endpoint, handler)
    rc = cli.main(["param", "apply", "paper", "--unit", "t1", "--connect", endpoint,
                   "--json", "-"])  # fmt: skip
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    expected = commands.profile_settings("paper")
    assert out["applied"] == out["of"] == len(expected)
    assert [(c.name, c.value) for c in seen] == [(n, pytest.approx(v)) for n, v in expected]
    refuse["name"] = expected[2][0]
    seen.clear()
    rc = cli.main(["param", "apply", "paper", "--unit", "t1", "--connect", endpoint])
    assert rc == commands.EXIT_REJECTED
    assert len(seen) == 3  # stopped at the refusal
    assert f"2 of {len(expected)} parameters set" in capsys.readouterr().err
