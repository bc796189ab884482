"""CPU-heavy parsing and measuring off the API's event loop: in a bounded pool of processes.

``json.loads`` of a 50 MB map or walk holds the GIL for seconds, so a thread would still stall every
other request (``/healthz`` took 2.8 s). The API configures a pool (:func:`configure`); anywhere else (a
worker, the CLI, a test of a service) :func:`run` calls the function in place. At most ``2 x processes``
calls are submitted at once (the rest wait), so queued uploads cannot pile up in the pool. Calls on
small inputs (under ``INLINE_BYTES``) run in place: they take a millisecond, and in the pool they
would wait behind the large ones.
"""

from __future__ import annotations

import multiprocessing
import os
import tempfile
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

T = TypeVar("T")

_lock = threading.Lock()
_pool: ProcessPoolExecutor | None = None
_processes = 0
_slots: threading.BoundedSemaphore | None = None
_nice = 0


def configure(processes: int, nice: int = 0) -> None:
    """Run :func:`run`'s calls in ``processes`` worker processes (0: in the calling thread), each at
    niceness ``nice`` above the API's. The processes start now, in the background: started by the
    first upload, their imports took the CPU from the requests being served."""
    global _processes, _slots, _pool, _nice
    with _lock:
        if processes == _processes and nice == _nice:
            return
        _nice = nice
        if _pool is not None:
            _pool.shutdown(wait=False, cancel_futures=True)
            _pool = None
        _processes = processes
        _slots = threading.BoundedSemaphore(2 * processes) if processes else None
    if processes:
        pool = _get_pool()
        for _ in range(processes):
            pool.submit(_warm)


def _start_process(pid: int, nice: int) -> None:
    """In each pool process: lower its priority by ``nice``; exit when the API process ``pid`` is gone
    (killed: nothing would shut us down)."""
    if nice:
        os.nice(nice)

    def watch() -> None:
        while os.getppid() == pid:
            time.sleep(1.0)
        os._exit(0)

    threading.Thread(target=watch, name="watch-parent", daemon=True).start()


def _warm() -> None:
    """Import what the pool's calls use (the services import the engine) and compile its kernels."""
    from app.engine import jsondoc
    from app.services import maps, walks  # noqa: F401

    jsondoc.json_depth(b"[]")


def _get_pool() -> ProcessPoolExecutor:
    global _pool
    with _lock:
        if _pool is None:
            # spawn: forking a process with live threads (uvicorn, numba) is unsafe
            _pool = ProcessPoolExecutor(
                _processes,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_start_process,
                initargs=(os.getpid(), _nice),
            )
        return _pool


#: bytes arguments larger than this go to the pool through a temporary file: pickling them would
#: hold the GIL for the copy, writing a file does not
_FILE_ARG_BYTES = 1 << 20


#: calls whose bytes, text and array arguments add up to less than this run in the calling thread
INLINE_BYTES = 256 * 1024


def _size_bytes(value: Any) -> int:
    if isinstance(value, bytes | bytearray | str):
        return len(value)
    return int(getattr(value, "nbytes", 0))


def run(fn: Callable[..., T], *args: Any) -> T:
    """``fn(*args)`` in the pool if one is configured and the input is large, else here; exceptions
    propagate as raised. ``fn`` and its arguments must pickle (a module-level function)."""
    slots = _slots
    if slots is None or sum(_size_bytes(a) for a in args) < INLINE_BYTES:
        return fn(*args)
    with slots, tempfile.TemporaryDirectory(prefix="feetslam-cpu-") as folder:
        sent = tuple(_FileArg.of(a, folder, i) for i, a in enumerate(args))
        try:
            return _get_pool().submit(_call, fn, sent).result()
        except BrokenProcessPool:  # a pool process died (killed, out of memory): start a new pool once
            global _pool
            with _lock:
                _pool = None
            return _get_pool().submit(_call, fn, sent).result()


class _FileArg:
    """A large bytes argument, passed as the path of a file holding it."""

    def __init__(self, path: str):
        self.path = path

    @classmethod
    def of(cls, value: Any, folder: str, i: int) -> Any:
        if not isinstance(value, bytes) or len(value) <= _FILE_ARG_BYTES:
            return value
        path = os.path.join(folder, f"arg{i}")
        with open(path, "wb") as fh:
            fh.write(value)
        return cls(path)


def _call(fn: Callable[..., T], args: tuple) -> T:
    loaded = []
    for a in args:
        if isinstance(a, _FileArg):
            with open(a.path, "rb") as fh:
                a = fh.read()
        loaded.append(a)
    return fn(*loaded)
