"""The per-step Gaussian noise of a run (sensor noise, Dryden turbulence): counter-based, and
laid out so that XLA vectorises it over a batch.

A run's stream (sensors, turbulence) has a key of two 32-bit words, ``jax.random.fold_in`` of
the run's key with the stream's number (:func:`stream_words`).  The normals of control step
``k`` are then a pure function of that key, ``k`` and their index ``i``:

* **bits**: block ``b`` of step ``k`` is Threefry-2x32 (20 rounds; Salmon, Moraes, Dror and
  Shaw, "Parallel random numbers: as easy as 1, 2, 3", SC 2011) of the counter ``(k, b)`` under
  the stream key: the very function of ``jax.extend.random.threefry_2x32`` (tested bit for bit),
  written word by word so that each word is one array of the batch's shape;
* **uniforms**: the 52 high bits ``j`` of the block's 64 give ``u = (j + 1/2) 2^-52``, in
  ``(0, 1)`` with neither end reached (exact in float64);
* **normals**: Box-Muller on the pair of blocks ``(2m, 2m + 1)``: with
  ``r = sqrt(-2 ln u_2m)`` and ``a = 2 pi u_2m+1``, normal ``2m`` is ``r cos a`` and normal
  ``2m + 1`` is ``r sin a`` (an odd count drops the last sine), with :func:`birotor.fastmath.sincos`
  (under 1 ulp) whatever ``[sim] trig`` says: XLA's own ``sin`` and ``cos`` are two readers of
  ``a``, and XLA copies the whole Threefry computation into each of them.

Why not ``jax.random.normal(fold_in(key, k), (n,))``, as the loop did before: under ``vmap`` that
puts the ``n`` draws on a trailing axis of length ``n``, which XLA's CPU backend does not
vectorise: 6 normals cost about 460 ns per run and step (Threefry 190 ns, the inverse error
function 270 ns) against about 90 ns here, on this project's 2-core machine (``docs/performance.md``).
For the same reason the callers keep the normals as separate arrays and never ``stack`` them in
the loop: XLA fuses what feeds a concatenation into it, and does not vectorise that loop.
The draws are as reproducible as before (a run's normals depend on its key only, never on the
batch, the chunk or the worker), but they are not ``jax.random.normal``'s numbers.

The streams of a seed, here too: a run's key (:func:`key_data`; run ``index`` of a batch or study
has its own) and the generator that draws run ``index``'s vehicle in a study
(:func:`draw_generator`), both children of ``SeedSequence(seed)``'s run ``index``, so they are
independent of each other and of the number of runs, the chunks and the workers.  Every seed (a
run's, a study's, a tuning's; ``--seed`` and ``seed =``) is checked by :func:`check_seed`, the
one place that says what a seed is.  The command line checks ``--seed`` before JAX loads, so this
module imports JAX where it draws, not when it is imported.
"""

from __future__ import annotations

import numbers
import zlib
from typing import TYPE_CHECKING, Any

import numpy as np

from birotor.config import ConfigError, shorten

if TYPE_CHECKING:
    from jax import Array

_ROT = ((13, 15, 26, 6), (17, 29, 16, 24))  # Threefry-2x32's rotation constants
_PARITY = 0x1BD11BDA  # its key-schedule constant
_HALF = 2.0**-53  # u = (j + 1/2) 2^-52
#: Seeds are the integers in ``[0, SEED_LIMIT)``: what ``numpy.random.SeedSequence`` takes, whose
#: streams make a run's key (:func:`key_data`) and its drawn vehicle (:func:`draw_generator`).
SEED_LIMIT = 2**64


def check_seed(seed: Any, name: str = "seed") -> int:
    """``seed`` as an ``int`` if it is an integer in ``[0, 2^64)`` (:data:`SEED_LIMIT`); otherwise
    a :class:`~birotor.config.ConfigError`, one line naming ``name`` and the value.  A bool is
    not a seed."""
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or not 0 <= seed < SEED_LIMIT:
        raise ConfigError(f"{name} must be an integer in [0, 2^64), got {shorten(seed)}")
    return int(seed)


def key_data(seed: int, index: int | None = None) -> np.ndarray:
    """The raw key (2 uint32, threefry) of a run's streams (sensor noise, turbulence, the
    components' draws): from ``SeedSequence(seed)`` for a single run, or for run ``index`` of a
    batch or study from ``SeedSequence(seed, spawn_key=(index, 0))``, the first child of the run's
    own sequence ``SeedSequence(seed).spawn(n)[index]`` (whose stream draws the run's vehicle:
    :func:`draw_generator`), so the two streams are independent."""
    seed = check_seed(seed)
    ss = (np.random.SeedSequence(seed) if index is None
          else np.random.SeedSequence(seed, spawn_key=(index, 0)))
    return ss.generate_state(2, dtype=np.uint32)


def draw_generator(seed: int, index: int) -> np.random.Generator:
    """The generator of run ``index``'s drawn values in a study of ``seed``
    (:meth:`birotor.montecarlo.Uncertainty.draw`): ``default_rng(SeedSequence(seed,
    spawn_key=(index,)))``, which is ``SeedSequence(seed).spawn(n)[index]`` without spawning the
    others."""
    return np.random.default_rng(np.random.SeedSequence(check_seed(seed), spawn_key=(index,)))


#: The numbers of the named streams of a run (``jax.random.fold_in(key, number)``): the per-step
#: stream and the initial draw of each built-in component.  Any other name gets numbers from its
#: CRC-32 (:func:`stream_numbers`), so a component's draws depend on its stream's name only.
STREAMS: dict[str, tuple[int, int]] = {"sensors": (0, 3), "wind": (1, 2)}


def stream_numbers(name: str) -> tuple[int, int]:
    """``(per-step, initial)`` stream numbers of the stream called ``name``."""
    if name in STREAMS:
        return STREAMS[name]
    h = zlib.crc32(name.encode())
    return (h | 16) & 0xFFFFFFFE, (h | 16) | 1  # never one of the built-in numbers (0-3)


def stream_words(key: Array, which: int) -> tuple[Array, Array]:
    """The two 32-bit words of a run's stream ``which``: ``fold_in(key, which)``'s key data."""
    import jax

    d = jax.random.key_data(jax.random.fold_in(key, which))
    return d[..., 0], d[..., 1]


def stream_keys(key: Array, name: str) -> tuple[tuple[Array, Array], Array]:
    """The per-step words (:func:`stream_words`) and the initial key of the stream ``name`` of a
    run's (typed) ``key``."""
    import jax

    step, init = stream_numbers(name)
    return stream_words(key, step), jax.random.fold_in(key, init)


def _rotl(x: Array, r: int) -> Array:
    import jax.numpy as jnp

    return (x << jnp.uint32(r)) | (x >> jnp.uint32(32 - r))


def threefry2x32(k0: Array, k1: Array, x0: Array, x1: Array) -> tuple[Array, Array]:
    """Threefry-2x32 with 20 rounds of the counter ``(x0, x1)`` under the key ``(k0, k1)`` (all
    uint32, broadcast together): ``jax.extend.random.threefry_2x32((k0, k1), [x0, x1])``, word
    by word."""
    import jax.numpy as jnp

    ks = (k0, k1, k0 ^ k1 ^ jnp.uint32(_PARITY))
    x0 = x0 + ks[0]
    x1 = x1 + ks[1]
    for i in range(5):
        for r in _ROT[i % 2]:
            x0 = x0 + x1
            x1 = _rotl(x1, r) ^ x0
        x0 = x0 + ks[(i + 1) % 3]
        x1 = x1 + ks[(i + 2) % 3] + jnp.uint32(i + 1)
    return x0, x1


def uniform(words: tuple[Array, Array], k: Array, b: int) -> Array:
    """Uniform ``b`` of step ``k`` (``0 <= k < 2^32``) of the stream ``words``, in ``(0, 1)``
    (``k`` and the words broadcast together)."""
    import jax.numpy as jnp

    k0, k1 = words
    shape = jnp.broadcast_shapes(jnp.shape(k0), jnp.shape(k))
    y0, y1 = threefry2x32(k0, k1, jnp.broadcast_to(jnp.asarray(k).astype(jnp.uint32), shape),
                          jnp.full(shape, b, dtype=jnp.uint32))
    return bits_to_uniform(y0, y1)


def bits_to_uniform(y0: Array, y1: Array) -> Array:
    """``(j + 1/2) 2^-52`` from the 52 high bits ``j`` of the 64-bit block ``(y0, y1)``."""
    import jax
    import jax.numpy as jnp

    j = (y0.astype(jnp.uint64) << jnp.uint64(20)) | (y1 >> jnp.uint32(12)).astype(jnp.uint64)
    one_two = jax.lax.bitcast_convert_type(j | jnp.uint64(0x3FF0000000000000), jnp.float64)  # [1, 2)
    return (one_two - 1.0) + _HALF


def normals(words: tuple[Array, Array], k: Array, n: int) -> list[Array]:
    """The ``n`` standard normals of step ``k`` of the stream ``words``, one array each (of the
    words' shape): Box-Muller on consecutive pairs of uniforms."""
    import jax.numpy as jnp

    from birotor import fastmath

    out: list[Array] = []
    for m in range((n + 1) // 2):
        r = jnp.sqrt(-2.0 * jnp.log(uniform(words, k, 2 * m)))
        s, c = fastmath.sincos((2.0 * jnp.pi) * uniform(words, k, 2 * m + 1))
        out += [r * c, r * s]
    return out[:n]


__all__ = ["SEED_LIMIT", "bits_to_uniform", "check_seed", "draw_generator", "key_data", "normals",
           "stream_keys", "stream_numbers", "stream_words", "threefry2x32", "uniform"]
