"""The firmware parameter table (``params.toml``): id, name, unit, type, default, bounds.

The STM32 firmware, its emulator and the bridge share this one table; the bridge looks a
parameter up by name and sends its numeric ``id`` in ``ParamGet``/``ParamSet``.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from importlib import resources
from typing import Literal

ParamType = Literal["float", "int", "bool"]


@dataclass(frozen=True)
class ParamSpec:
    """One firmware parameter. ``default``, ``minimum`` and ``maximum`` are in ``unit``."""

    id: int
    name: str
    unit: str
    type: ParamType
    default: float
    minimum: float
    maximum: float
    read_only: bool
    description: str

    def check(self, value: float) -> str | None:
        """Why ``value`` cannot be set (a short reason), or None if it can."""
        if self.read_only:
            return "read-only"
        if not math.isfinite(value):
            return "not finite"
        if not self.minimum <= value <= self.maximum:
            return f"outside [{self.minimum:g}, {self.maximum:g}] {self.unit}"
        if self.type != "float" and value != round(value):
            return f"not an integer ({self.type})"
        return None


class ParamTable(Mapping[str, ParamSpec]):
    """Parameters by name (a read-only mapping), with lookup by id."""

    def __init__(self, specs: list[ParamSpec]) -> None:
        self._by_name = {s.name: s for s in specs}
        self._by_id = {s.id: s for s in specs}
        if len(self._by_name) != len(specs) or len(self._by_id) != len(specs):
            raise ValueError("parameter names and ids must be unique")

    def __getitem__(self, name: str) -> ParamSpec:
        return self._by_name[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._by_name)

    def __len__(self) -> int:
        return len(self._by_name)

    def by_id(self, param_id: int) -> ParamSpec | None:
        """The parameter with this id, or None."""
        return self._by_id.get(param_id)

    def defaults(self) -> dict[str, float]:
        """Name -> default value."""
        return {s.name: s.default for s in self._by_name.values()}


def _spec(row: Mapping[str, object], where: str) -> ParamSpec:
    try:
        spec = ParamSpec(
            id=int(row["id"]),  # type: ignore[call-overload]
            name=str(row["name"]),
            unit=str(row["unit"]),
            type=str(row["type"]),  # type: ignore[arg-type]
            default=float(row["default"]),  # type: ignore[arg-type]
            minimum=float(row["min"]),  # type: ignore[arg-type]
            maximum=float(row["max"]),  # type: ignore[arg-type]
            read_only=bool(row.get("read_only", False)),
            description=str(row["description"]),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{where}: bad parameter row: {exc}") from exc
    if spec.type not in ("float", "int", "bool"):
        raise ValueError(f"{where}: unknown type {spec.type!r}")
    if not spec.minimum <= spec.default <= spec.maximum:
        raise ValueError(f"{where}: default of {spec.name} outside its bounds")
    return spec


def parse_params(text: str, source: str = "params.toml") -> ParamTable:
    """Parse a parameter table from TOML text (``[[param]]`` rows)."""
    data = tomllib.loads(text)
    rows = data.get("param", [])
    return ParamTable([_spec(r, f"{source} param #{i + 1}") for i, r in enumerate(rows)])


def load_params() -> ParamTable:
    """The packaged firmware parameter table."""
    text = resources.files("skyhold.schemas").joinpath("params.toml").read_text("utf-8")
    return parse_params(text)
