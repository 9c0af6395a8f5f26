"""Ctrl-C for compiled flights, without a thread or a host callback in the loop.

XLA runs a jitted computation on the CPU synchronously, so Python sees a SIGINT only when the
computation returns.  The simulator therefore flies a run in segments of about 2^16 run-steps
(:func:`birotor.sim.api.fly`) and checks between two of them.  Two things can hide a Ctrl-C from
that check, and this module covers both:

* Python's own handler raises ``KeyboardInterrupt`` wherever the main thread happens to be; if
  that is a garbage-collection callback (JAX installs one), the exception is printed as
  "Exception ignored" and lost.  The command line installs :func:`install`, a handler that also
  records the request, so the next check (:func:`check`) raises it again;
* a plant stepped by compiled code (MuJoCo's FFI handler) reads :func:`requested` and ends its
  call, so a long segment of a slow plant ends early; :func:`birotor.sim.api.fly` turns the
  failed call into ``KeyboardInterrupt``.

The request is process-wide (SIGINT goes to the process) and is cleared by :func:`clear` (the
command line does so when it reports the interrupt).
"""

from __future__ import annotations

import signal
import threading
from typing import Any

_requested = threading.Event()


def request() -> None:
    """Record a cancel request (what the SIGINT handler of :func:`install` does)."""
    _requested.set()


def requested() -> bool:
    """Whether a cancel was requested and not yet cleared."""
    return _requested.is_set()


def clear() -> None:
    _requested.clear()


def check() -> None:
    """Raise ``KeyboardInterrupt`` if a cancel was requested (between two segments)."""
    if _requested.is_set():
        raise KeyboardInterrupt


def _handler(signum: int, frame: Any) -> None:
    _requested.set()
    raise KeyboardInterrupt


def install() -> Any:
    """Handle SIGINT by recording the request and raising ``KeyboardInterrupt`` (in the main
    thread; a no-op elsewhere).  Returns the previous handler (for :func:`restore`)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGINT, _handler)


def restore(previous: Any) -> None:
    """Put back the SIGINT handler :func:`install` replaced, and clear the request."""
    _requested.clear()
    if previous is not None and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, previous)


__all__ = ["check", "clear", "install", "request", "requested", "restore"]
