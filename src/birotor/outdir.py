"""Output folders: one writer at a time, nothing written or removed outside, and no earlier
result mistaken for the one being written.

Every command that fills a folder (``montecarlo``, ``tune``, ``reproduce``, ``validate``) goes
through this module:

* :func:`locked` takes the folder's lock (``.birotor.lock``, an exclusive ``flock`` on Linux and
  macOS) for as long as the command writes; a second writer is refused with a one-line
  :class:`~birotor.config.ConfigError` naming the holder (command, PID, start).  **Stale locks:**
  the kernel ends a ``flock`` with the process that holds it, however it ends (``kill -9``
  included), so a lock file left by a dead holder is simply taken over.  Where the file system
  has no ``flock`` (some network file systems), the lock file is created exclusively and a file
  whose holder's PID is no longer alive on this host is stale and taken over.  The lock is
  re-entrant within one process (a study locks its folder, and its report writes under the
  same lock).
* :func:`subdir`, :func:`remove` and :func:`remove_tree` never follow a symbolic link inside
  the folder: a path inside it whose folders include a link (``chunks -> /elsewhere``) is
  refused with a one-line error, and removing a link removes the link alone.  The folder
  itself may be a link (``results -> /scratch/results``); a dangling one is refused clearly
  (:func:`prepare`).  Files are written by :func:`birotor.files.atomic_path`: a temporary name
  beside the target, then ``os.replace``, which replaces a link and never writes through it.
* :func:`begin` marks the folder's results incomplete (``status.json``, ``"status":
  "incomplete"``) and removes the outputs of an earlier run; :func:`finish` marks it complete.
  A folder whose ``status.json`` does not say ``complete`` holds no valid result
  (``reproduce`` keeps its richer ``manifest.json`` instead).

Checks against a concurrent, hostile process that swaps folders for links between the check and
the write (a race) are out of scope: the checks protect a user's own mistakes and old folders.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import socket
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from birotor.config import ConfigError, check_path, file_label

#: The lock file of an output folder.
LOCK = ".birotor.lock"
#: The status marker of an output folder.
STATUS = "status.json"

try:  # POSIX
    import fcntl
except ImportError:  # pragma: no cover - Windows: the PID rule alone
    fcntl = None  # type: ignore[assignment]

#: The locks this process holds: resolved folder -> [fd, depth, command].
_held: dict[str, list[Any]] = {}


def label(path: str | Path) -> str:
    """How a folder is named in a message or a success line: its path, as ``repr`` when it holds
    a newline or another character that is not printable (one line, always)."""
    return file_label(path)


def prepare(text: Any, what: str = "--out") -> Path:
    """The output folder ``text`` (a user's path), created and checked writable.

    Refused with a one-line :class:`ConfigError`: an empty path or one with a NUL byte, a
    dangling symbolic link, an existing file that is not a folder, a folder that cannot be
    created or written.
    """
    d = check_path(text, what)
    if d.is_symlink() and not d.exists():
        raise ConfigError(f"{what}: {label(d)} is a symbolic link to {label(os.readlink(d))}, which "
                          "does not exist; remove the link or point it at a folder")
    if d.exists() and not d.is_dir():
        raise ConfigError(f"{what}: {label(d)} exists and is not a folder")
    try:
        d.mkdir(parents=True, exist_ok=True)
        probe = d / f".birotor-write-test.{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"{what}: cannot write to {label(d)}: {exc.strerror or exc}") from None
    return d


# --------------------------------------------------------------------------------------------
# The lock
# --------------------------------------------------------------------------------------------


def _holder_text(raw: str) -> str:
    try:
        h = json.loads(raw)
        return (f"birotor {h.get('command', '?')} (PID {h.get('pid', '?')} on {h.get('host', '?')}, "
                f"since {h.get('started', '?')})")
    except (ValueError, AttributeError):
        return "another birotor run"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def _holder_record(command: str) -> bytes:
    return json.dumps({"command": command, "pid": os.getpid(), "host": socket.gethostname(),
                       "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}).encode()


def _refuse(out: Path, what: str, raw: str) -> ConfigError:
    return ConfigError(f"{what}: {label(out)} is in use by {_holder_text(raw)}; wait for it to "
                       f"end, or write into another folder")


def _acquire_flock(path: Path, out: Path, what: str, command: str) -> int | None:
    """The locked descriptor of ``path``; ``None`` where the file system has no ``flock``."""
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    while True:
        try:
            fd = os.open(path, flags, 0o644)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise ConfigError(f"{what}: {label(path)} is a symbolic link; remove it") from None
            raise ConfigError(f"{what}: cannot create the lock {label(path)}: "
                              f"{exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raw = os.pread(fd, 4096, 0).decode("utf-8", "replace")
            os.close(fd)
            raise _refuse(out, what, raw) from None
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
                return None
            raise
        try:  # the file may have been removed by a holder releasing it: lock the current one
            same = os.stat(path, follow_symlinks=False)
            mine = os.fstat(fd)
            if (same.st_ino, same.st_dev) != (mine.st_ino, mine.st_dev):
                raise FileNotFoundError
        except FileNotFoundError:
            os.close(fd)
            continue
        os.ftruncate(fd, 0)
        os.pwrite(fd, _holder_record(command), 0)
        return fd


def _acquire_pidfile(path: Path, out: Path, what: str, command: str) -> int:
    """The lock by exclusive creation, for file systems without ``flock`` (the PID rule)."""
    for _ in range(3):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o644)
        except FileExistsError:
            try:
                raw = path.read_text(encoding="utf-8", errors="replace")
                h = json.loads(raw)
                stale = h.get("host") == socket.gethostname() and not _pid_alive(int(h["pid"]))
            except (OSError, ValueError, KeyError, TypeError):
                raw, stale = "", False
            if not stale:
                raise _refuse(out, what, raw) from None
            path.unlink(missing_ok=True)  # its holder is dead: take it over
            continue
        os.write(fd, _holder_record(command))
        return fd
    raise _refuse(out, what, "")


@contextlib.contextmanager
def locked(out: Path, command: str, what: str = "--out") -> Iterator[Path]:
    """Hold the lock of the folder ``out`` (created if missing) for the block (module docstring).

    Raises :class:`ConfigError` (one line) when another process holds it.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    key = str(out.resolve())
    if key in _held:  # re-entrant within this process
        _held[key][1] += 1
        try:
            yield out
        finally:
            _held[key][1] -= 1
        return
    path = out / LOCK
    fd = _acquire_flock(path, out, what, command) if fcntl is not None else None
    if fd is None:
        fd = _acquire_pidfile(path, out, what, command)
    _held[key] = [fd, 1, command]
    try:
        yield out
    finally:
        del _held[key]
        try:  # remove the file while still holding it, then release
            path.unlink(missing_ok=True)
        finally:
            os.close(fd)


def holds_lock(out: Path) -> bool:
    """Whether this process holds the lock of ``out``."""
    return str(Path(out).resolve()) in _held


# --------------------------------------------------------------------------------------------
# Paths inside the folder: never through a symbolic link
# --------------------------------------------------------------------------------------------


def inside(out: Path, rel: str | Path, what: str = "--out") -> Path:
    """``out / rel`` for a relative ``rel`` that stays inside ``out`` through real folders only.

    Raises :class:`ConfigError` when ``rel`` is absolute, climbs out (``..``), or when a folder
    on the way (below ``out``) is a symbolic link or not a folder.  The last part may be
    anything (a file, a link, nothing yet).
    """
    p = Path(rel)
    if p.is_absolute() or not p.parts or ".." in p.parts:
        raise ConfigError(f"{what}: {label(p)} is not a path inside {label(out)}")
    cur = Path(out)
    for part in p.parts[:-1]:
        cur = cur / part
        if cur.is_symlink():
            raise ConfigError(f"{what}: {label(cur)} is a symbolic link (to {label(os.readlink(cur))}); "
                              "birotor writes and removes only through real folders inside an output "
                              "folder: remove the link")
        if cur.exists() and not cur.is_dir():
            raise ConfigError(f"{what}: {label(cur)} is not a folder")
    return Path(out) / p


def subdir(out: Path, rel: str | Path, what: str = "--out") -> Path:
    """The real folder ``out / rel``, created (with its parents) if missing; a symbolic link on
    the way is refused (:func:`inside`)."""
    p = inside(out, Path(rel) / "_", what).parent
    if p.is_symlink():
        raise ConfigError(f"{what}: {label(p)} is a symbolic link (to {label(os.readlink(p))}); "
                          "birotor writes only into real folders inside an output folder: remove the link")
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{what}: {label(p)} is not a folder")
    p.mkdir(parents=True, exist_ok=True)
    return p


def _reachable(out: Path, rel: str | Path) -> Path | None:
    """``out / rel`` when it lies inside ``out`` through real folders, else ``None`` (a path
    through a link is left alone)."""
    try:
        return inside(out, rel)
    except ConfigError:
        return None


def remove(out: Path, rel: str | Path) -> bool:
    """Remove the file (or the link itself) ``out / rel``; a path through a symbolic link, a
    folder, or nothing is left alone.  Returns whether something was removed."""
    p = _reachable(out, rel)
    if p is None or not (p.is_symlink() or p.is_file()):
        return False
    p.unlink(missing_ok=True)
    return True


def remove_tree(out: Path, rel: str | Path) -> bool:
    """Remove the folder ``out / rel`` and what it holds; a link there is removed as a link (what
    it points to is left alone), a path through a link is left alone.  Returns whether something
    was removed."""
    p = _reachable(out, rel)
    if p is None:
        return False
    if p.is_symlink() or p.is_file():
        p.unlink(missing_ok=True)
        return True
    if not p.is_dir():
        return False
    shutil.rmtree(p)  # never follows the links inside (they are removed as links)
    return True


def remove_empty_dirs(out: Path, rels: Iterable[str | Path]) -> None:
    """Remove the folders ``out / rel`` that are empty, deepest first (real folders only)."""
    for rel in sorted({Path(r) for r in rels}, key=lambda q: -len(q.parts)):
        p = _reachable(out, rel)
        if p is not None and p != Path(out) and p.is_dir() and not p.is_symlink() and not any(p.iterdir()):
            p.rmdir()


# --------------------------------------------------------------------------------------------
# The status marker
# --------------------------------------------------------------------------------------------


def mark(out: Path, command: str, status: str, **info: Any) -> None:
    """Write ``status.json`` (atomically): ``{"status": ..., "command": ..., ...}``."""
    from birotor.files import atomic_write_text

    atomic_write_text(Path(out) / STATUS, json.dumps({
        "status": status, "command": command, "pid": os.getpid(),
        "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"), **info}, indent=2, default=str) + "\n")


def read_status(out: Path) -> dict[str, Any] | None:
    """The folder's ``status.json`` (``None`` when missing or unreadable)."""
    try:
        d = json.loads((Path(out) / STATUS).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) else None


def begin(out: Path, command: str, outputs: Iterable[str | Path] = (),
          trees: Iterable[str | Path] = ()) -> None:
    """Mark ``out`` incomplete, then remove an earlier run's ``outputs`` (files) and ``trees``
    (folders), never through a link.  Call it holding the lock (:func:`locked`)."""
    mark(out, command, "incomplete")
    for rel in outputs:
        remove(out, rel)
    for rel in trees:
        remove_tree(out, rel)


def finish(out: Path, command: str, **info: Any) -> None:
    """Mark ``out`` complete (the last write of a command)."""
    mark(out, command, "complete", **info)


__all__ = ["LOCK", "STATUS", "begin", "finish", "holds_lock", "inside", "label", "locked", "mark",
           "prepare", "read_status", "remove", "remove_empty_dirs", "remove_tree", "subdir"]
