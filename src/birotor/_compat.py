"""The versions of JAX and MuJoCo birotor works with, checked when ``birotor`` is imported.

The range is the one declared in ``pyproject.toml``: the lower bound the oldest version the
test suite passed with, the upper bound the next major version (JAX follows effort-based
versioning since 0.5: a new ``0.X`` may need work to adopt, so it is JAX's major version).  An
installed version outside the range stops the import with one line naming the version found
and the range (and, where it is the uncaught error of a command line, nothing more: no
traceback).  ``BIROTOR_ALLOW_VERSIONS=1`` lets a developer try another version anyway.

The versions are read from the installed packages' metadata (nothing is imported: MuJoCo is
loaded only by the plants that need it).
"""

from __future__ import annotations

import os
import re
import sys
from importlib.metadata import PackageNotFoundError, version
from types import TracebackType
from typing import Any

#: Supported versions: package -> (lowest, first unsupported).  Keep in step with pyproject.toml.
SUPPORTED: dict[str, tuple[str, str]] = {
    "jax": ("0.8.0", "0.11"),
    "jaxlib": ("0.8.0", "0.11"),
    "mujoco": ("4.0.0", "5"),
}


class IncompatibleVersion(ImportError):
    """An installed JAX or MuJoCo outside the supported range."""


def _key(text: str) -> tuple[int, ...]:
    """The numeric release of a version string: ``"0.4.38.dev20241201"`` -> ``(0, 4, 38)``."""
    m = re.match(r"\s*v?(\d+(?:\.\d+)*)", text)
    return tuple(int(p) for p in m.group(1).split(".")) if m else ()


def problems(installed: dict[str, str | None] | None = None) -> list[str]:
    """One sentence per installed package outside :data:`SUPPORTED` (``installed``: name ->
    version, ``None`` if missing; default: what is installed)."""
    found = installed if installed is not None else {name: _installed(name) for name in SUPPORTED}
    out = []
    for name, (lo, hi) in SUPPORTED.items():
        v = found.get(name)
        if v is None:  # not installed: its own import error says so, where it is needed
            continue
        if not _key(lo) <= _key(v) < _key(hi):
            out.append(f"{name} {v} is installed, birotor supports {name} >= {lo}, < {hi}")
    return out


def _installed(name: str) -> str | None:
    try:
        return version(name)
    except PackageNotFoundError:
        return None


def _one_line_hook(previous: Any) -> Any:
    """``sys.excepthook`` printing an :class:`IncompatibleVersion` as one line, else ``previous``."""
    def hook(tp: type[BaseException], exc: BaseException, tb: TracebackType | None) -> None:
        if isinstance(exc, IncompatibleVersion):
            print(f"birotor: error: {exc}", file=sys.stderr)
            return
        previous(tp, exc, tb)
    return hook


def check() -> None:
    """Raise :class:`IncompatibleVersion` (one line) when JAX or MuJoCo is outside the range."""
    if os.environ.get("BIROTOR_ALLOW_VERSIONS"):
        return
    bad = problems()
    if bad:
        sys.excepthook = _one_line_hook(sys.excepthook)  # an uncaught one: this line alone
        raise IncompatibleVersion("; ".join(bad) + " (install the tested versions: pip install -c "
                                  "requirements.lock -e . ; or set BIROTOR_ALLOW_VERSIONS=1 to try anyway)")


check()  # at import: ``birotor/__init__.py`` imports this module first

__all__ = ["SUPPORTED", "IncompatibleVersion", "check", "problems"]
