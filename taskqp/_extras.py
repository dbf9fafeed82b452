"""Optional dependencies: one check that names the extra to install when a feature's package is missing."""

from __future__ import annotations

import importlib.util

from .exceptions import BackendNotInstalledError


def require(feature: str, extra: str, *modules: str) -> None:
    """Raise ``BackendNotInstalledError`` naming ``pip install 'taskqp[extra]'`` if any of ``modules`` is missing."""
    missing = [name for name in modules if _missing(name)]
    if missing:
        raise BackendNotInstalledError(
            f"{feature} needs {', '.join(missing)}, which is not installed; install the {extra!r} extra: "
            f"pip install 'taskqp[{extra}]'")


def _missing(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is None
    except (ImportError, ValueError):  # a module set to None in sys.modules, or a broken parent package
        return True
