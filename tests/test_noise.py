"""The per-step noise of a run (:mod:`birotor.noise`): JAX's Threefry word for word, uniforms in
(0, 1), standard normals, and draws that depend on the key, the step and the index only."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jax.extend.random import threefry_2x32
from scipy import stats

from birotor import noise
from birotor.sensors import key_data

U32 = st.integers(0, 2**32 - 1)


@pytest.mark.slow  # many keys (about 9 s)
@settings(max_examples=50, deadline=None)
@given(U32, U32, st.lists(st.tuples(U32, U32), min_size=1, max_size=8))
def test_threefry_is_jaxs_word_for_word(k0, k1, counters):
    x0 = np.array([c[0] for c in counters], dtype=np.uint32)
    x1 = np.array([c[1] for c in counters], dtype=np.uint32)
    key = jnp.array([k0, k1], dtype=jnp.uint32)
    want = np.asarray(threefry_2x32(key, jnp.concatenate([jnp.asarray(x0), jnp.asarray(x1)])))
    y0, y1 = noise.threefry2x32(jnp.uint32(k0), jnp.uint32(k1), jnp.asarray(x0), jnp.asarray(x1))
    np.testing.assert_array_equal(np.concatenate([np.asarray(y0), np.asarray(y1)]), want)


def _words(seed: int = 3, which: int = 0) -> tuple[jax.Array, jax.Array]:
    with jax.enable_x64(True):
        return noise.stream_words(jax.random.wrap_key_data(jnp.asarray(key_data(seed))), which)


def test_uniform_is_the_52_high_bits_plus_half_an_ulp_strictly_inside_0_1():
    words = _words()
    ks = np.arange(5000)
    with jax.enable_x64(True):
        u = np.asarray(noise.uniform(words, jnp.asarray(ks), 3))
        y0, y1 = noise.threefry2x32(*words, jnp.asarray(ks, dtype=jnp.uint32),
                                    jnp.full(ks.shape, 3, jnp.uint32))
    hi, lo = np.asarray(y0).astype(np.uint64), (np.asarray(y1) >> np.uint32(12)).astype(np.uint64)
    j = (hi << np.uint64(20)) | lo
    np.testing.assert_array_equal(u, (j.astype(np.float64) + 0.5) * 2.0**-52)
    assert np.all((u > 0) & (u < 1))
    # the extreme blocks give the extreme uniforms, never 0 or 1
    with jax.enable_x64(True):
        lo = float(noise.bits_to_uniform(jnp.uint32(0), jnp.uint32(0)))
        hi = float(noise.bits_to_uniform(jnp.uint32(2**32 - 1), jnp.uint32(2**32 - 1)))
    assert lo == 2.0**-53 and hi == 1.0 - 2.0**-53


def test_normals_are_standard_normal_and_independent():
    words = _words(11)
    ks = jnp.arange(40000)
    with jax.enable_x64(True):
        z = np.stack([np.asarray(a) for a in noise.normals(words, ks, 6)], -1)  # (40000, 6)
    flat = z.reshape(-1)
    n = flat.size
    assert abs(flat.mean()) < 4 / np.sqrt(n)
    assert abs(flat.std() - 1) < 4 / np.sqrt(2 * n)
    assert stats.kstest(flat, "norm").pvalue > 1e-3
    # the cosine and sine of one pair, the pairs of a step and consecutive steps: uncorrelated
    c = np.corrcoef(np.concatenate([z[1:], z[:-1]], axis=1).T)
    assert np.abs(c - np.eye(12)).max() < 5 / np.sqrt(len(z))
    # and the pair's radius and angle are independent: the squared normals of a pair too
    assert abs(np.corrcoef(z[:, 0] ** 2, z[:, 1] ** 2)[0, 1]) < 5 / np.sqrt(len(z))
    # the sample's extremes are where 240,000 normals put them (P(max |z| > 5.5) is about 1 %)
    assert 3.5 < np.abs(flat).max() < 5.5


def test_a_draw_depends_on_key_step_and_index_only():
    """Batched or single, in a ``vmap`` or not, an odd count or the next even one: the same
    numbers; another stream, another step or another key: other numbers."""
    with jax.enable_x64(True):
        keys = jnp.stack([jnp.asarray(key_data(5, i)) for i in range(4)])
        words = jax.vmap(lambda r: jnp.stack(noise.stream_words(jax.random.wrap_key_data(r), 0)))(keys)
        batched = jax.jit(jax.vmap(lambda w, k: jnp.stack(noise.normals((w[0], w[1]), k, 5))))(
            words, jnp.array([0, 1, 2, 70000]))
        for i, k in enumerate((0, 1, 2, 70000)):
            single = jnp.stack(noise.normals((words[i, 0], words[i, 1]), k, 6))
            np.testing.assert_array_equal(np.asarray(batched[i]), np.asarray(single[:5]))
        other_stream = np.asarray(noise.normals(_words(5, 1), 0, 5))
        assert not np.any(np.asarray(noise.normals(_words(5, 0), 0, 5)) == other_stream)
        assert not np.any(np.asarray(batched[0]) == np.asarray(batched[1]))


@pytest.mark.parametrize("n", [0, 1, 2, 5, 12])
def test_normals_count(n):
    with jax.enable_x64(True):
        out = noise.normals(_words(), 4, n)
    assert len(out) == n and all(jnp.shape(a) == () and a.dtype == jnp.float64 for a in out)


@pytest.mark.parametrize("bad", [-1, 2**64, 1.0, "3", None, True, np.float64(2.0)])
def test_check_seed_refuses_what_is_no_seed_in_one_line_naming_the_value(bad):
    from birotor.config import ConfigError

    with pytest.raises(ConfigError) as exc:
        noise.check_seed(bad, "--seed")
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("--seed must be an integer in [0, 2^64), got ")
    assert repr(bad) in msg


@pytest.mark.parametrize("good", [0, 7, 2**64 - 1, np.int64(5), np.uint64(2**63)])
def test_check_seed_gives_a_python_int(good):
    got = noise.check_seed(good)
    assert type(got) is int and got == int(good)


def test_every_seed_is_checked_by_check_seed(vehicle):
    """simulate, resolve, the vehicle draws and the bootstraps refuse a seed with its message."""
    import birotor
    from birotor.config import ConfigError
    from birotor.experiment import resolve
    from birotor.montecarlo import NONE
    from birotor.stats import bootstrap_quantile, summarize

    for call in (lambda: birotor.simulate(birotor.make_controller("cbfl", vehicle), birotor.Hover(),
                                          seed=-1),
                 lambda: resolve({"seed": -1}),
                 lambda: NONE.draw(-1, 0),
                 lambda: bootstrap_quantile([1.0, 2.0], 0.5, seed=-1),
                 lambda: summarize({"status": np.array(["ok"])}, [], seed=-1)):
        with pytest.raises(ConfigError, match=r"seed'? must be an integer in \[0, 2\^64\), got -1"):
            call()
