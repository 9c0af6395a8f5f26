"""Ctrl-C for compiled flights: a cooperative cancel through supported JAX interfaces.

XLA runs a jitted computation on the CPU synchronously, in C++, so the main thread cannot run
Python's signal handler until the computation returns (a 50 s batch would ignore Ctrl-C for
its whole length).  :func:`run` therefore runs the computation on a worker thread (with the
caller's ``jax_enable_x64``, a thread-local setting) and waits for it in short, interruptible
waits.  On ``KeyboardInterrupt`` it asks every running flight to
stop (:func:`request`) and waits for the computation to end; the flight's loop checks the
request every :data:`EVERY` control steps through :func:`tick` (a ``jax.pure_callback`` inside a
``lax.cond``, so it costs one host call per :data:`EVERY` steps, not per step) and ends with an
XLA error that :func:`run` turns back into the ``KeyboardInterrupt``.  A host callback of a
plant (MuJoCo) calls :func:`check` itself.

The request is process-wide on purpose: Ctrl-C (SIGINT) goes to the process, and every flight
running in it stops.  It is cleared when :func:`run` re-raises.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

#: Control steps between two checks of the cancel request inside a flight (about 0.05 s of a
#: 1 kHz paper-plant flight; a callback costs about 0.4 ms on a 2-core machine).
EVERY = 4096

#: How often (s) the waiting thread wakes to let Python handle a signal.
POLL = 0.05

_requested = threading.Event()


class Cancelled(Exception):
    """Raised inside a host callback when a cancel was requested (becomes an XLA error)."""


class _QuietCancel(logging.Filter):
    """Keep JAX's "pure_callback failed" traceback off stderr when the failure is a cancel."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        return not isinstance(exc, Cancelled)


logging.getLogger("jax._src.callback").addFilter(_QuietCancel())


def request() -> None:
    """Ask every flight running in this process to stop at its next check."""
    _requested.set()


def requested() -> bool:
    return _requested.is_set()


def check(*_: Any) -> None:
    """Raise :class:`Cancelled` if a cancel was requested (call it from host callbacks)."""
    if _requested.is_set():
        raise Cancelled("cancelled by Ctrl-C")


def _host_check(k: np.ndarray) -> np.ndarray:
    check()
    return np.zeros(np.shape(k), np.int32)


def tick(k: jax.Array, every: int = EVERY) -> jax.Array:
    """Traced: check the cancel request at control steps ``k`` that are multiples of ``every``;
    returns an int32 zero.  The caller must keep the result (add it to its carry and return it),
    or XLA removes the check as dead code."""
    k = jnp.asarray(k, jnp.int32)
    return jax.lax.cond(
        k % every == 0,
        lambda kk: jax.pure_callback(_host_check, jax.ShapeDtypeStruct((), jnp.int32), kk,
                                     vmap_method="broadcast_all"),
        lambda kk: jnp.zeros((), jnp.int32),
        k,
    )


def _is_cancel(exc: BaseException) -> bool:
    return isinstance(exc, Cancelled) or "cancelled by Ctrl-C" in str(exc)


def run(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)`` with its outputs ready, stoppable by Ctrl-C within about one check.

    Raises ``KeyboardInterrupt`` when interrupted (after the computation has ended: nothing
    keeps running), and whatever ``fn`` raises otherwise.
    """
    box: dict[str, Any] = {}
    x64 = bool(jax.config.jax_enable_x64)  # a thread-local setting: the worker takes the caller's

    done = threading.Event()

    def work() -> None:
        try:
            with jax.enable_x64(x64):
                box["out"] = jax.block_until_ready(fn(*args))
        except BaseException as e:  # handed to the caller's thread
            box["err"] = e
        finally:
            done.set()

    th = threading.Thread(target=work, name="birotor-flight", daemon=True)
    th.start()
    try:
        while not done.wait(POLL):
            pass
    except KeyboardInterrupt:
        request()
        done.wait()
        _requested.clear()
        raise
    finally:
        th.join()
    if "err" in box:
        err = box["err"]
        if _is_cancel(err):  # another thread's Ctrl-C stopped this flight
            raise KeyboardInterrupt from None
        raise err
    return box["out"]
