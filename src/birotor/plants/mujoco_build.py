"""Build the MuJoCo plant's compiled XLA FFI handler (``_mujoco_ffi.cc``).

Usage::

    python -m birotor.plants.mujoco_build [--cxx c++] [--quiet]

It compiles ``_mujoco_ffi.cc`` with the C++ compiler (``$CXX``, else ``c++``/``g++``) against
the headers jaxlib ships (``jax.ffi.include_dir()``) and MuJoCo's (the ``mujoco`` wheel's
``include/``), links it to the wheel's ``libmujoco`` (found at run time through an rpath to the
wheel's folder) and writes :func:`~birotor.plants.mujoco_engine.library_path` atomically.
``make setup`` runs it.  Without a compiler it says so in one line and exits 1: the package
still imports and the paper and rigid plants fly; the mujoco plant then refuses in one line.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path


def _compiler(given: str | None) -> str | None:
    for name in (given, os.environ.get("CXX"), "c++", "g++", "clang++"):
        if name and shutil.which(name):
            return name
    return None


def command(cxx: str, out: Path) -> list[str]:
    """The compiler's command line that builds the handler into ``out``."""
    import jax
    import mujoco

    mj = Path(mujoco.__file__).parent
    lib = mj / f"libmujoco.so.{mujoco.__version__}"
    if not lib.is_file():
        candidates = sorted(mj.glob("libmujoco.so*"))
        if not candidates:
            raise FileNotFoundError(f"no libmujoco.so in {mj}")
        lib = candidates[0]
    src = Path(__file__).with_name("_mujoco_ffi.cc")
    return [cxx, "-O2", "-std=c++17", "-shared", "-fPIC", "-Wall", "-Wno-unused-function",
            # the shipped headers as system headers: their own warnings are not ours
            "-isystem", str(jax.ffi.include_dir()), "-isystem", str(mj / "include"), str(src), "-o", str(out),
            f"-L{mj}", f"-l:{lib.name}", f"-Wl,-rpath,{mj}", "-pthread"]


def build(cxx: str | None = None, quiet: bool = False) -> Path:
    """Compile the handler; returns its path.  Raises ``RuntimeError`` (one line) on failure."""
    from birotor.plants.mujoco_engine import library_path

    found = _compiler(cxx)
    if found is None:
        raise RuntimeError("no C++ compiler (c++, g++ or $CXX): install one (Debian: apt-get install g++)")
    target = library_path()
    fd, tmp = tempfile.mkstemp(prefix=".mujoco_ffi-", suffix=".so", dir=target.parent)
    os.close(fd)
    try:
        cmd = command(found, Path(tmp))
        if not quiet:
            print(" ".join(cmd))
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            tail = " ".join((res.stderr or res.stdout).split())[-600:]
            raise RuntimeError(f"{found} failed to build {target.name}: {tail}")
        os.chmod(tmp, 0o755)  # mkstemp made it private
        os.replace(tmp, target)  # atomic: a process loading it sees the old or the new one
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cxx", default=None, help="C++ compiler (default: $CXX, c++, g++)")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    try:
        path = build(args.cxx, args.quiet)
    except (RuntimeError, OSError, ImportError) as exc:
        print(f"birotor: the mujoco plant's compiled step was not built: {exc}", file=sys.stderr)
        return 1
    if not args.quiet:
        print(f"built {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
