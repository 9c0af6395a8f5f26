"""A Python function as an XLA FFI handler on the CPU (``jax.ffi``), through ``ctypes``.

``jax.pure_callback`` costs about 0.2 ms per call inside a jitted loop on a CPU (measured with an
empty callback); an FFI call costs XLA a function-pointer call.  The
handler here is a ``ctypes`` function pointer that speaks XLA's typed FFI C ABI
(``xla/ffi/api/c_api.h``, shipped with jaxlib: the call frame, its argument and result buffers,
the metadata query, errors) and hands a Python function numpy views of the buffers: about
15 us per call with one operand and one result, against 0.2 ms for ``pure_callback``, measured
on this project's 2-core machine.

Only what the C ABI needs is written here: no attributes (pass numbers as operands), buffers of
the dtypes of :data:`DTYPES`.  The function runs with the GIL (``ctypes`` takes it) on whichever
thread XLA runs the call; an exception it raises becomes an XLA error (``JaxRuntimeError`` at
the caller, naming the target and the exception), never a crash.  :func:`call` and :func:`wait`
run a jitted function so that Ctrl-C stops it within one handler call.

Example
-------
>>> def double(ins, outs):
...     outs[0][...] = 2 * ins[0]
>>> register("double", double)  # doctest: +SKIP
>>> jax.ffi.ffi_call("double", jax.ShapeDtypeStruct((3,), jnp.float64),
...                  vmap_method="broadcast_all")(jnp.ones(3))  # doctest: +SKIP
"""

from __future__ import annotations

import ctypes
import math
import struct
import threading
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

# --- the C ABI (xla/ffi/api/c_api.h, XLA_FFI_API_MAJOR 0) -----------------------------------

_EXTENSION_METADATA = 1  # XLA_FFI_Extension_Metadata
_STAGE_EXECUTE = 3  # XLA_FFI_ExecutionStage_EXECUTE
_ERROR_INTERNAL = 13  # XLA_FFI_Error_Code_INTERNAL
_ERROR_CANCELLED = 1  # XLA_FFI_Error_Code_CANCELLED
#: The FFI version this handler is written against (major, minor): the call frame, buffers and
#: metadata used here are those of version 0.1 and unchanged since.
API_VERSION = (0, 1)

#: XLA_FFI_DataType -> (ctypes element, numpy dtype) for the buffers a handler may see.
DTYPES: dict[int, tuple[type, np.dtype]] = {
    1: (ctypes.c_bool, np.dtype(np.bool_)),  # PRED
    4: (ctypes.c_int32, np.dtype(np.int32)),  # S32
    5: (ctypes.c_int64, np.dtype(np.int64)),  # S64
    8: (ctypes.c_uint32, np.dtype(np.uint32)),  # U32
    11: (ctypes.c_float, np.dtype(np.float32)),  # F32
    12: (ctypes.c_double, np.dtype(np.float64)),  # F64
}


class _ExtensionBase(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_size_t), ("type", ctypes.c_int), ("next", ctypes.c_void_p)]


class _ApiVersion(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_size_t), ("extension_start", ctypes.c_void_p),
                ("major_version", ctypes.c_int), ("minor_version", ctypes.c_int)]


class _Metadata(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_size_t), ("api_version", _ApiVersion),
                ("traits", ctypes.c_uint32)]


class _MetadataExtension(ctypes.Structure):
    _fields_ = [("extension_base", _ExtensionBase), ("metadata", ctypes.POINTER(_Metadata))]


class _Buffer(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_size_t), ("extension_start", ctypes.c_void_p),
                ("dtype", ctypes.c_int), ("data", ctypes.c_void_p), ("rank", ctypes.c_int64),
                ("dims", ctypes.POINTER(ctypes.c_int64))]


class _List(ctypes.Structure):  # XLA_FFI_Args and XLA_FFI_Rets
    _fields_ = [("struct_size", ctypes.c_size_t), ("extension_start", ctypes.c_void_p),
                ("size", ctypes.c_int64), ("types", ctypes.POINTER(ctypes.c_int)),
                ("items", ctypes.POINTER(ctypes.c_void_p))]


class _Attrs(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_size_t), ("extension_start", ctypes.c_void_p),
                ("size", ctypes.c_int64), ("types", ctypes.c_void_p), ("names", ctypes.c_void_p),
                ("attrs", ctypes.c_void_p)]


class _CallFrame(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_size_t), ("extension_start", ctypes.POINTER(_ExtensionBase)),
                ("api", ctypes.c_void_p), ("ctx", ctypes.c_void_p), ("stage", ctypes.c_int),
                ("args", _List), ("rets", _List), ("attrs", _Attrs), ("future", ctypes.c_void_p)]


class _ErrorCreateArgs(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_size_t), ("extension_start", ctypes.c_void_p),
                ("message", ctypes.c_char_p), ("errc", ctypes.c_int)]


# XLA_FFI_Api: struct_size, extension_start, XLA_FFI_Api_Version (24 bytes), internal_api, then
# the function pointers, XLA_FFI_Error_Create first.
_ERROR_CREATE_OFFSET = 2 * ctypes.sizeof(ctypes.c_void_p) + ctypes.sizeof(_ApiVersion) \
    + ctypes.sizeof(ctypes.c_void_p)
_ERROR_CREATE = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.POINTER(_ErrorCreateArgs))
_HANDLER = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_void_p)


def _error(api: int, message: str, code: int = _ERROR_INTERNAL) -> int:
    """An ``XLA_FFI_Error*`` made by XLA's own ``XLA_FFI_Error_Create`` (it copies the text)."""
    create = _ERROR_CREATE(ctypes.c_void_p.from_address(api + _ERROR_CREATE_OFFSET).value)
    args = _ErrorCreateArgs(ctypes.sizeof(_ErrorCreateArgs), None, message.encode()[:2000], code)
    return int(create(ctypes.byref(args)) or 0)


# The fields read on every call, unpacked from the bytes of the structures (``ctypes.string_at``
# and ``struct``: a fraction of a microsecond, where each ``ctypes`` field access costs ~0.5 us).
# (bytes read: up to the last field used, never past what XLA wrote; pointers are 8 bytes)
_FRAME_SIZE = _CallFrame.rets.offset + _List.items.offset + 8
_BUFFER_SIZE = ctypes.sizeof(_Buffer)
if ctypes.sizeof(ctypes.c_void_p) != 8:  # pragma: no cover - jaxlib ships 64-bit builds only
    raise ImportError("birotor.xla_ffi needs a 64-bit Python")


def _reader(fields: list[tuple[int, str]], size: int) -> struct.Struct:
    """A ``struct`` that reads ``(offset, format)`` fields of a ``size``-byte structure."""
    fmt, pos = "=", 0
    for off, code in sorted(fields):
        fmt += f"{off - pos}x{code}" if off > pos else code
        pos = off + struct.calcsize("=" + code)
    return struct.Struct(fmt + (f"{size - pos}x" if size > pos else ""))


_FRAME = _reader([(_CallFrame.extension_start.offset, "Q"), (_CallFrame.api.offset, "Q"),
                  (_CallFrame.stage.offset, "i"),
                  (_CallFrame.args.offset + _List.size.offset, "q"),
                  (_CallFrame.args.offset + _List.items.offset, "Q"),
                  (_CallFrame.rets.offset + _List.size.offset, "q"),
                  (_CallFrame.rets.offset + _List.items.offset, "Q")], _FRAME_SIZE)
_BUFFER = _reader([(_Buffer.dtype.offset, "i"), (_Buffer.data.offset, "Q"),
                   (_Buffer.rank.offset, "q"), (_Buffer.dims.offset, "Q")], _BUFFER_SIZE)
_string_at = ctypes.string_at
_ptr = ctypes.c_void_p.from_address


def _view(address: int, cache: dict) -> np.ndarray:
    """A numpy view of the ``XLA_FFI_Buffer`` at ``address`` (no copy).

    Views are cached by the descriptor's bytes and its dimensions: a view made for the same
    memory, type and shape is the same view (XLA reuses a loop's buffers from one iteration to
    the next)."""
    raw = _string_at(address, _BUFFER_SIZE)
    code, data, rank, dims = _BUFFER.unpack(raw)
    key = (raw, _string_at(dims, 8 * rank)) if rank else raw
    v = cache.get(key)
    if v is None:
        shape = struct.unpack(f"={rank}q", key[1]) if rank else ()
        if code not in DTYPES:
            raise TypeError(f"a buffer of XLA_FFI_DataType {code}; supported: "
                            + ", ".join(str(d) for _, d in DTYPES.values()))
        ctype, dtype = DTYPES[code]
        n = math.prod(shape)
        if n == 0 or not data:
            return np.empty(shape, dtype=dtype)
        v = np.frombuffer((ctype * n).from_address(data), dtype=dtype).reshape(shape)
        if len(cache) >= 256:
            cache.clear()
        cache[key] = v
    return v


class Handler:
    """The ``ctypes`` function pointer of a Python function ``fn(ins, outs)`` (lists of numpy
    views of the operands and of the results, which ``fn`` fills)."""

    def __init__(self, name: str, fn: Callable[[list[np.ndarray], list[np.ndarray]], None]) -> None:
        self.name, self.fn = name, fn
        self._views: dict = {}
        self.pointer = _HANDLER(self._call)  # kept alive with the handler
        self.address = ctypes.cast(self.pointer, ctypes.c_void_p).value

    def _call(self, frame: int) -> int:
        try:
            return self._handle(frame)
        except BaseException:  # noqa: BLE001 - e.g. a second Ctrl-C while the first is reported
            try:
                return _error(_ptr(frame + _CallFrame.api.offset).value, f"{self.name}: {INTERRUPTED}",
                              _ERROR_CANCELLED)
            except BaseException:  # noqa: BLE001 - nothing left to report with
                return 0

    def _handle(self, frame: int) -> int:
        try:
            if not getattr(_THREAD, "kept", False):
                _keep_thread_state()
            if _CANCEL.is_set():  # Ctrl-C in wait(): end the computation here
                raise KeyboardInterrupt
            ext, api, stage, n_args, args, n_rets, rets = _FRAME.unpack(_string_at(frame, _FRAME_SIZE))
            if ext and ctypes.c_int.from_address(ext + _ExtensionBase.type.offset).value \
                    == _EXTENSION_METADATA:  # XLA asks which version of the ABI we speak
                meta = _MetadataExtension.from_address(ext).metadata.contents
                meta.api_version = _ApiVersion(ctypes.sizeof(_ApiVersion), None, *API_VERSION)
                meta.traits = 0
                return 0
            if stage != _STAGE_EXECUTE:
                return 0
            cache = self._views
            ins = [_view(a, cache) for a in struct.unpack(f"={n_args}Q", _string_at(args, 8 * n_args))]
            outs = [_view(a, cache) for a in struct.unpack(f"={n_rets}Q", _string_at(rets, 8 * n_rets))]
            self.fn(ins, outs)
            return 0
        except KeyboardInterrupt:  # the computation ends; call() and wait() raise KeyboardInterrupt
            return _error(_ptr(frame + _CallFrame.api.offset).value, f"{self.name}: {INTERRUPTED}",
                          _ERROR_CANCELLED)
        except BaseException as exc:  # noqa: BLE001 - never unwind into XLA
            return _error(_ptr(frame + _CallFrame.api.offset).value,
                          f"{self.name}: {type(exc).__name__}: {exc}")


_THREAD = threading.local()
_ENSURE = ctypes.pythonapi.PyGILState_Ensure
_ENSURE.restype = ctypes.c_int


def _keep_thread_state() -> None:
    """Keep this thread's Python thread state from one call to the next.

    ``ctypes`` takes the GIL for each call (``PyGILState_Ensure``); on a thread that Python did
    not start (XLA's), that creates a thread state and the matching release destroys it after
    the call: about 18 us per call, measured.  One more ``PyGILState_Ensure``, never released,
    keeps the state (one per XLA thread that calls a handler, until the process exits)."""
    _ENSURE()
    _THREAD.kept = True


#: Set while an interrupted computation is being ended (every handler call then fails at once).
_CANCEL = threading.Event()
#: The text of the error of a handler call ended by an interrupt.
INTERRUPTED = "interrupted (Ctrl-C)"


def _interrupted(exc: BaseException) -> bool:
    return f": {INTERRUPTED}" in str(exc)


def call(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)`` (a jitted function) and :func:`wait` for its results: a Ctrl-C while it
    runs raises ``KeyboardInterrupt``, whether XLA runs it on this thread (the handler sees the
    interrupt and the call fails with an XLA error, turned back into the interrupt here) or on
    another (:func:`wait`)."""
    try:
        out = fn(*args)
    except Exception as exc:
        if _interrupted(exc):
            raise KeyboardInterrupt from None
        raise
    return wait(out)


def wait(tree: Any) -> Any:
    """Wait for the arrays of ``tree`` (an asynchronous jitted call's results), interruptibly.

    Waiting inside ``block_until_ready`` leaves Ctrl-C pending until the whole computation ends,
    which with an FFI handler in a long loop (MuJoCo) can take minutes.  Here a helper thread
    blocks and the main thread waits on an event (which Ctrl-C interrupts, and which wakes the
    moment the results are ready).  On ``KeyboardInterrupt`` every handler call fails at once,
    the computation ends with that error, and ``KeyboardInterrupt`` is raised.  Returns
    ``tree``; an error of the computation is raised as it is.
    """
    done = threading.Event()
    failed: list[BaseException] = []

    def block() -> None:
        try:
            jax.block_until_ready(tree)
        except BaseException as exc:  # noqa: BLE001 - handed to the waiting thread
            failed.append(exc)
        finally:
            done.set()

    threading.Thread(target=block, name="birotor-wait", daemon=True).start()
    try:
        done.wait()
    except KeyboardInterrupt:
        _CANCEL.set()
        try:
            done.wait()  # a computation with FFI calls ends at the next one; others run out
        finally:
            _CANCEL.clear()
        raise
    if failed:
        if _interrupted(failed[0]):  # a handler saw the interrupt
            raise KeyboardInterrupt from None
        raise failed[0]
    return tree


_REGISTERED: dict[str, Handler] = {}


def register(name: str, fn: Callable[[list[np.ndarray], list[np.ndarray]], None]) -> Handler:
    """Register ``fn`` as the CPU FFI target ``name`` (once per process and name: registering the
    same function again returns its handler; another function under the same name is an
    error)."""
    h = _REGISTERED.get(name)
    if h is not None and h.fn is not fn:
        raise ValueError(f"the FFI target {name!r} is registered to another function")
    if h is None:
        h = Handler(name, fn)
        jax.ffi.register_ffi_target(name, jax.ffi.pycapsule(h.address), platform="cpu")
        _REGISTERED[name] = h
    return h


__all__ = ["API_VERSION", "DTYPES", "INTERRUPTED", "Handler", "call", "register", "wait"]
