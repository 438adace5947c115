"""skyhold: a two-axis inertially stabilised platform that keeps a telescope on the Moon."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("skyhold")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
