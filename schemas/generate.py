"""Write the JSON Schema files in ``schemas/json/`` from the message types.

Usage: ``python -m skyhold.schemas.generate [--check]``. ``--check`` exits 1 if any file
differs from what the types generate (the tests run the same comparison).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from skyhold.schemas import messages

JSON_DIR = Path(__file__).resolve().parent / "json"


def render(name: str) -> str:
    """The exact text of one schema file."""
    return json.dumps(messages.json_schema(name), indent=2, sort_keys=True) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Write (or with ``--check`` compare) every schema file; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare instead of writing")
    args = parser.parse_args(argv)
    stale = []
    for name in messages.MESSAGE_TYPES:
        path = JSON_DIR / messages.schema_file_name(name)
        text = render(name)
        if args.check:
            if not path.exists() or path.read_text("utf-8") != text:
                stale.append(path.name)
        else:
            path.write_text(text, "utf-8")
    if stale:
        print("stale schema files (run python -m skyhold.schemas.generate):", *stale)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
