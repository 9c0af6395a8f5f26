"""JAX's persistent compilation cache for the command line (a second cold start skips compiling).

The cache lives in ``$BIROTOR_CACHE_DIR`` (default ``~/.cache/birotor/jax``); setting
``BIROTOR_NO_CACHE=1`` turns it off.  The library never turns it on by itself: only the
commands of :mod:`birotor.cli` do, so a user's own JAX configuration is left alone.
"""

from __future__ import annotations

import os
from pathlib import Path


def enable_compile_cache() -> None:
    """Turn on JAX's persistent compilation cache (silently skipped if the folder is not writable)."""
    if os.environ.get("BIROTOR_NO_CACHE"):
        return
    import jax

    cache = os.environ.get("BIROTOR_CACHE_DIR") or str(Path.home() / ".cache" / "birotor" / "jax")
    try:
        Path(cache).mkdir(parents=True, exist_ok=True)
    except (OSError, ValueError):
        return
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
