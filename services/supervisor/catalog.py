"""The recorder's view of the bus message registry in ``skyhold.schemas.messages``."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

import msgspec

from skyhold.schemas import messages
from skyhold.supervisor.recorder import Decoded


class MessageCatalog:
    """Validates bus JSON with the msgspec types and serves their JSON Schemas.

    A payload that msgspec cannot decode as its declared type (bad JSON, missing or
    unknown fields, a bound violated) raises ``ValueError``. Valid payloads are written to
    MCAP unchanged: on the bus they already are JSON.
    """

    def __init__(self, types: dict[str, Any] | None = None) -> None:
        self._types = dict(messages.MESSAGE_TYPES if types is None else types)
        self._decoders: dict[str, msgspec.json.Decoder[Any]] = {}
        self._schemas: dict[str, bytes] = {}

    def names(self) -> list[str]:
        return sorted(self._types)

    def json_schema(self, name: str) -> bytes | None:
        if name not in self._types:
            return None
        text = self._schemas.get(name)
        if text is None:
            schema = (
                messages.json_schema(name)
                if name in messages.MESSAGE_TYPES
                else msgspec.json.schema(self._types[name])
            )
            text = self._schemas[name] = json.dumps(schema, sort_keys=True).encode()
        return text

    def decode_struct(self, name: str, payload: bytes) -> Any:
        """The typed message; ``ValueError`` if it does not conform (or name unknown)."""
        try:
            return self.decoder(name)(payload)
        except msgspec.DecodeError as exc:  # ValidationError is a DecodeError
            raise ValueError(str(exc)) from exc

    def decoder(self, name: str) -> Callable[[bytes], Any]:
        """The validating decode function of a known schema (payload -> typed message;
        raises ``msgspec.DecodeError``, a ``ValueError``); ``ValueError`` if unknown."""
        dec = self._decoders.get(name)
        if dec is None:
            if name not in self._types:
                raise ValueError(f"unknown schema {name!r}")
            dec = self._decoders[name] = msgspec.json.Decoder(self._types[name])
        return dec.decode

    def decode(self, name: str, payload: bytes) -> Decoded:
        obj = self.decode_struct(name, payload)
        stamp = getattr(obj, "stamp_ns", None)
        if stamp is None:
            ts = getattr(obj, "timestamp", None)  # foxglove.CompressedImage
            if ts is not None:
                stamp = int(ts.sec) * 1_000_000_000 + int(ts.nsec)
        seq = getattr(obj, "seq", None)
        return Decoded(
            json_bytes=payload,
            stamp_ns=int(stamp) if stamp is not None else None,
            seq=int(seq) if seq is not None else None,
        )
