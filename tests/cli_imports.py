"""What a command loads before it answers: a fresh interpreter runs ``main(argv)``."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Sequence

_PROBE = (
    "import importlib, json, sys\n"
    "main = importlib.import_module(sys.argv[1]).main\n"
    "for argv in json.loads(sys.argv[2]):\n"
    "    try:\n"
    "        rc = main(argv)\n"
    "    except SystemExit as exc:\n"
    "        rc = exc.code\n"
    "    assert rc in (0, 2), (argv, rc)\n"
    "print(json.dumps(sorted(m for m in json.loads(sys.argv[3]) if m in sys.modules)))\n"
)


def modules_loaded_by(
    module: str, argvs: Sequence[Sequence[str]], watched: Sequence[str]
) -> list[str]:
    """Which of ``watched`` (module names) a fresh interpreter has loaded after calling
    ``module.main(argv)`` for each of ``argvs``, every one of which must end in exit 0
    (help) or 2 (a usage error)."""
    res = subprocess.run(
        [sys.executable, "-c", _PROBE, module, json.dumps(argvs), json.dumps(watched)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    loaded: list[str] = json.loads(res.stdout.strip().splitlines()[-1])
    return loaded
