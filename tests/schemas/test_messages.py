"""Bus message types against their JSON Schema files, units and validation."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import msgspec
import pytest

from skyhold.schemas import generate, messages

JSON_DIR = Path(generate.__file__).parent / "json"
UNIT = re.compile(r"\(([^()]+)\)")


@pytest.mark.parametrize("name", list(messages.MESSAGE_TYPES))
def test_schema_files_are_exactly_what_the_types_generate(name: str) -> None:
    path = JSON_DIR / messages.schema_file_name(name)
    assert path.read_text("utf-8") == generate.render(name), (
        f"{path.name} drifted from schemas/messages.py: run python -m skyhold.schemas.generate"
    )


def test_no_stray_schema_files() -> None:
    expected = {messages.schema_file_name(n) for n in messages.MESSAGE_TYPES}
    assert {p.name for p in JSON_DIR.glob("*.schema.json")} == expected


def test_generate_check_detects_drift(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for name in messages.MESSAGE_TYPES:
        (tmp_path / messages.schema_file_name(name)).write_text(generate.render(name))
    monkeypatch.setattr(generate, "JSON_DIR", tmp_path)
    assert generate.main(["--check"]) == 0
    (tmp_path / "skyhold.Heartbeat.schema.json").write_text("{}")
    assert generate.main(["--check"]) == 1


def _objects(schema: dict[str, Any]) -> list[dict[str, Any]]:
    found = [schema] if "properties" in schema else []
    for sub in schema.get("$defs", {}).values():
        found += _objects(sub)
    return found


def _is_numeric(prop: dict[str, Any]) -> bool:
    kinds = [prop.get("type")] + [p.get("type") for p in prop.get("anyOf", [])]
    if prop.get("type") == "array":
        kinds += [i.get("type") for i in prop.get("prefixItems", [])]
    return any(k in ("number", "integer") for k in kinds)


@pytest.mark.parametrize("name", list(messages.MESSAGE_TYPES))
def test_every_numeric_field_states_its_unit(name: str) -> None:
    schema = json.loads((JSON_DIR / messages.schema_file_name(name)).read_text())
    for obj in _objects(schema):
        for field, prop in obj["properties"].items():
            if _is_numeric(prop):
                assert UNIT.search(prop.get("description", "")), f"{name}.{field} has no unit"


@pytest.mark.parametrize("name", [n for n in messages.MESSAGE_TYPES if n.startswith("skyhold.")])
def test_every_skyhold_message_has_version_and_timestamp(name: str) -> None:
    schema = json.loads((JSON_DIR / messages.schema_file_name(name)).read_text())
    for obj in _objects(schema):
        if obj.get("title") in (None, "ParamInfo") and "stamp_ns" not in obj["properties"]:
            continue
        assert {"schema_version", "stamp_ns"} <= set(obj["properties"]), obj.get("title")


def test_command_union_decodes_by_tag_and_enforces_limits() -> None:
    decode = msgspec.json.Decoder(messages.Command).decode
    cmd = decode(b'{"command": "set_rate", "stamp_ns": 5, "yaw": 0.5, "pitch": -0.5}')
    assert isinstance(cmd, messages.SetRate) and cmd.yaw == 0.5
    for bad in (
        b'{"command": "set_rate", "stamp_ns": 5, "yaw": 40.0, "pitch": 0}',  # out of range
        b'{"command": "set_rate", "stamp_ns": 5, "yaw": "fast", "pitch": 0}',  # wrong type
        b'{"command": "set_rate", "stamp_ns": 5, "yaw": NaN, "pitch": 0}',  # not JSON
        b'{"command": "set_mode", "stamp_ns": 5, "mode": "safe"}',  # SAFE is watchdog-only
        b'{"command": "launch", "stamp_ns": 5}',  # unknown command
        b'{"command": "set_mode", "stamp_ns": 5, "mode": "idle", "extra": 1}',  # unknown field
    ):
        with pytest.raises((msgspec.ValidationError, msgspec.DecodeError)):
            decode(bad)


def test_every_command_variant_maps_to_the_command_schema() -> None:
    for variant in messages.COMMAND_TYPES:
        assert messages.schema_name(variant) == "skyhold.Command"
