"""skyhold: a two-axis inertially stabilised platform that keeps a telescope on the Moon.

The services live in their own folders of the repository (``services/<name>``, ``schemas``)
and are the subpackages ``skyhold.<name>``. An installed wheel holds them inside
``skyhold/``. Run from a source tree (``python -m pytest``, ``python -m skyhold``, an
editable install), :class:`_SourceTreeFinder` maps ``skyhold.<name>`` to its folder, so
no link is needed at run time: a checkout without symlinks (Windows, a zip archive) runs
the same. The links under ``skyhold/`` are there for mypy and editors only (README).
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import sys
from collections.abc import Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from types import ModuleType

try:
    __version__ = version("skyhold")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["SOURCE_DIRS", "__version__"]

#: subpackage -> its folder in the repository (the same mapping as pyproject's package-dir)
SOURCE_DIRS: dict[str, str] = {
    "schemas": "schemas",
    "vision_pi": "services/vision_pi",
    "mcu_bridge": "services/mcu_bridge",
    "supervisor": "services/supervisor",
    "plant_emulator": "services/plant_emulator",
}


class _SourceTreeFinder(importlib.abc.MetaPathFinder):
    """Finds ``skyhold.<name>`` in its repository folder (source trees only)."""

    def __init__(self, root: Path) -> None:
        self.root = root

    def find_spec(
        self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        parent, _, name = fullname.rpartition(".")
        if parent != __name__ or name not in SOURCE_DIRS:
            return None
        folder = self.root / SOURCE_DIRS[name]
        init = folder / "__init__.py"
        if not init.is_file():
            return None
        return importlib.util.spec_from_file_location(
            fullname, init, submodule_search_locations=[str(folder)]
        )


def _install_source_finder() -> None:
    root = Path(__file__).resolve().parent.parent
    if not (root / "pyproject.toml").is_file() or not (root / "services").is_dir():
        return  # an installed wheel: the subpackages are real folders of this package
    if not any(isinstance(f, _SourceTreeFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _SourceTreeFinder(root))


_install_source_finder()
