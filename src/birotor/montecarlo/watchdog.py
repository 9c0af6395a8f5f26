"""A Dask worker preload: the worker process ends when the study that started it ends, however it
ends (a ``kill -9`` or a batch scheduler's SIGKILL included, which no ``finally`` sees).

:func:`birotor.montecarlo.runner.local_cluster` starts its worker processes (children of the
study's process) with this module as their preload and the study's PID in
:data:`PARENT_ENV`.  :func:`dask_setup` starts a daemon thread that checks every
:data:`POLL` seconds that the worker's parent is still that process; when it is not (the parent
died and the worker was re-parented to init or a sub-reaper), the worker leaves at once with
``os._exit`` (its computation, in XLA's threads, is of no use to anyone any more).  A polling
thread rather than ``prctl(PR_SET_PDEATHSIG)``: the death signal follows the *thread* that
started the process, and Dask starts workers from threads that may end first.
"""

from __future__ import annotations

import os
import threading
import time
from typing import Any

#: The environment variable holding the PID of the study that started the worker.
PARENT_ENV = "BIROTOR_STUDY_PID"
#: Seconds between two checks of the parent.
POLL = 0.25
#: Exit code of a worker whose study died.
ORPHAN_EXIT = 70


def _watch(parent: int, poll: float) -> None:
    while True:
        if os.getppid() != parent:
            os._exit(ORPHAN_EXIT)
        time.sleep(poll)


def start(parent: int | None = None, poll: float = POLL) -> threading.Thread:
    """Start the watchdog thread of this process: it ends the process when its parent is no
    longer ``parent`` (default: :data:`PARENT_ENV`, else the parent at this call)."""
    if parent is None:
        text = os.environ.get(PARENT_ENV, "")
        parent = int(text) if text.isdigit() else os.getppid()
    th = threading.Thread(target=_watch, args=(parent, poll), name="birotor-watchdog", daemon=True)
    th.start()
    return th


def dask_setup(worker: Any = None) -> None:
    """Dask's preload hook (called once in the worker process)."""
    del worker
    start()


__all__ = ["ORPHAN_EXIT", "PARENT_ENV", "POLL", "dask_setup", "start"]
