"""A Python function as an XLA FFI target (birotor.xla_ffi): results, dtypes, batches, loops,
errors."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from birotor import xla_ffi

CALLS = {"n": 0}


def _affine(ins, outs):
    """``(x f64 (.., 3), k i32 (..), flag bool (..)) -> (2 x + k f64 (.., 3), count i32 (..))``"""
    x, k, flag = ins
    y, count = outs
    CALLS["n"] += 1
    y[...] = 2.0 * x + k[..., None]
    count[...] = np.where(flag, k + 1, -1)


def _boom(ins, outs):
    raise ValueError("the engine said no")


xla_ffi.register("birotor_test_affine", _affine)
xla_ffi.register("birotor_test_boom", _boom)


def _call(x, k, flag):
    shapes = (jax.ShapeDtypeStruct(x.shape, jnp.float64), jax.ShapeDtypeStruct(k.shape, jnp.int32))
    return jax.ffi.ffi_call("birotor_test_affine", shapes, vmap_method="broadcast_all")(x, k, flag)


def test_ffi_call_gives_the_functions_results_under_jit_and_vmap():
    with jax.enable_x64(True):
        x = jnp.arange(12.0).reshape(4, 3) / 7
        k = jnp.arange(4, dtype=jnp.int32)
        flag = jnp.asarray([True, False, True, True])
        y, c = jax.jit(_call)(x, k, flag)
        yv, cv = jax.jit(jax.vmap(_call))(x, k, flag)
        y0, c0 = _call(x[1], k[1], flag[1])
    ref = 2.0 * np.asarray(x) + np.arange(4)[:, None]
    assert np.asarray(y).tobytes() == ref.tobytes() == np.asarray(yv).tobytes()
    assert np.asarray(c).tolist() == [1, -1, 3, 4] == np.asarray(cv).tolist()
    assert np.asarray(y0).tobytes() == ref[1].tobytes() and int(c0) == -1


def test_ffi_call_inside_a_scan_runs_once_per_step():
    with jax.enable_x64(True):
        def body(x, _):
            y, c = _call(x, jnp.asarray(1, dtype=jnp.int32), jnp.asarray(True))
            return 0.5 * y, c

        before = CALLS["n"]
        x_end, counts = jax.jit(lambda x: jax.lax.scan(body, x, None, length=50))(jnp.zeros(3))
    # x -> 0.5 (2 x + 1) = x + 0.5: after 50 steps 25
    assert np.asarray(x_end).tolist() == [25.0] * 3 and np.asarray(counts).tolist() == [2] * 50
    assert CALLS["n"] - before == 50


def test_ffi_call_of_an_empty_batch():
    with jax.enable_x64(True):
        y, c = jax.jit(_call)(jnp.zeros((0, 3)), jnp.zeros(0, dtype=jnp.int32), jnp.zeros(0, dtype=bool))
    assert y.shape == (0, 3) and c.shape == (0,)


def test_an_exception_is_an_xla_error_naming_target_and_cause():
    f = jax.jit(jax.ffi.ffi_call("birotor_test_boom", jax.ShapeDtypeStruct((2,), jnp.float32),
                                 vmap_method="broadcast_all"))
    with pytest.raises(Exception, match="birotor_test_boom: ValueError: the engine said no"):
        jax.block_until_ready(f(jnp.ones(2, dtype=jnp.float32)))
    # and the target still works afterwards (nothing left broken)
    with jax.enable_x64(True):
        y, _ = _call(jnp.ones(3), jnp.asarray(0, dtype=jnp.int32), jnp.asarray(True))
    assert np.asarray(y).tolist() == [2.0] * 3


def test_register_twice_returns_the_handler_and_refuses_another_function():
    assert xla_ffi.register("birotor_test_affine", _affine).fn is _affine
    with pytest.raises(ValueError, match="registered to another function"):
        xla_ffi.register("birotor_test_affine", _boom)


def test_unsupported_dtype_is_an_error_not_a_crash():
    f = jax.ffi.ffi_call("birotor_test_affine", (jax.ShapeDtypeStruct((3,), jnp.float64),
                                                  jax.ShapeDtypeStruct((), jnp.int32)),
                         vmap_method="broadcast_all")
    why = "affine: TypeError: a buffer of XLA_FFI_DataType 18"
    with jax.enable_x64(True), pytest.raises(Exception, match=why):
        jax.block_until_ready(f(jnp.ones(3, dtype=jnp.complex128), jnp.asarray(0, dtype=jnp.int32),
                                jnp.asarray(True)))


def _slow(ins, outs):
    import time

    time.sleep(0.005)
    outs[0][...] = ins[0] + 1.0


xla_ffi.register("birotor_test_slow", _slow)


def test_ctrl_c_while_waiting_ends_the_computation_at_once():
    """Ctrl-C during a long loop of FFI calls raises KeyboardInterrupt within a few calls, not
    after the loop (2000 calls of 5 ms), and leaves the targets working."""
    import _thread
    import threading
    import time

    call = jax.ffi.ffi_call("birotor_test_slow", jax.ShapeDtypeStruct((), jnp.float32),
                            vmap_method="broadcast_all")
    f = jax.jit(lambda x: jax.lax.scan(lambda c, _: (call(c), None), x, None, length=2000)[0])
    jax.block_until_ready(jax.jit(call)(jnp.zeros((), dtype=jnp.float32)))  # compile the handler path
    timer = threading.Timer(0.3, _thread.interrupt_main)
    t0 = time.perf_counter()
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        xla_ffi.call(f, jnp.zeros((), dtype=jnp.float32))
    elapsed = time.perf_counter() - t0
    timer.join()
    assert elapsed < 5.0  # the whole loop takes 10 s; compilation included
    assert float(xla_ffi.call(jax.jit(call), jnp.ones((), dtype=jnp.float32))) == 2.0
