"""The local process pool of the "processes" scheduler, started early and cheaply.

A spawned worker is a fresh interpreter that re-imports the driver's main module and then, when it
unpickles its first task, every module of the stage functions (torch, cv2, onnxruntime, ...): seconds
per worker, paid again by each of them, before any work. Here the workers come from a *forkserver*
instead: one server process imports those modules once (`preload`), and every worker is a fork of
it, ready in milliseconds. The server is a clean single-threaded process, so forking it is safe where
forking the driver (with its threads, and possibly torch's OpenMP pool) would not be.

`WorkerPool.start` launches the server without waiting for it, so its imports overlap the driver's
planning; `open` then makes the executor, with no more processes than there are tasks (extra
processes fork on demand only when dask has that many tasks ready). The workers run with one
BLAS/OpenMP thread each: the variables are set when the server starts, and every fork inherits them.

The server outlives the run and is reused by later runs of the same driver process (its preloaded
modules are fixed by the first one). Where "forkserver" does not exist (Windows) the pool spawns.

**No orphans, whatever kills the driver.** A worker blocks reading its task queue, whose write end it
holds itself, so it would never notice the driver's death; and while a worker lives, the forkserver
(which waits for EOF on a pipe every worker holds a copy of) and multiprocessing's resource tracker
(likewise) live on too: a SIGKILL of the driver alone used to leave all three behind. Each worker
therefore runs a watchdog thread (`watch_driver`) that checks every `WATCH_INTERVAL_S` that the driver
is still the process it was (its pid and kernel start time, `superflow.schemas.lock.process_alive`) and
ends the worker at once when it is not. With the workers gone the forkserver and the tracker see their
EOF and exit by themselves. A thread rather than Linux's PR_SET_PDEATHSIG: a forked worker's parent is
the forkserver, not the driver, so the signal would fire on the wrong death, and a thread works on
every platform.
A command line can start the server even earlier, before its own heavy imports, with
`prestart_workers(["superflow.pipeline.run.graph"])`: the server's imports then overlap the driver's.
"""

from __future__ import annotations

import atexit
import logging
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Iterable, Iterator, Mapping
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from functools import partial
from typing import Any

from dask.multiprocessing import initialize_worker_process

from superflow.pipeline.base.errors import StageError
from superflow.schemas.lock import process_alive, process_start

logger = logging.getLogger(__name__)

# Inherited by the worker processes. Distributed workers started by a nanny get the same limits from
# dask's own `distributed.nanny.pre-spawn-environ` defaults.
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")
WATCH_INTERVAL_S = 0.5  # how often a worker checks that its driver lives (a stat of /proc: microseconds)
ORPHAN_EXIT_CODE = 75  # what a worker exits with when its driver is gone


def callable_module(fn: Any) -> str | None:
    """The module a (possibly partial or bound) callable lives in: what a worker imports to unpickle it."""
    while isinstance(fn, partial):
        fn = fn.func
    fn = getattr(fn, "core", fn)  # a typed stage's run: the module of its core (`typed.py`)
    module = getattr(fn, "__module__", None)
    return module if isinstance(module, str) and module not in ("__main__", "builtins") else None


def worker_modules(callables: Iterable[Any]) -> tuple[str, ...]:
    """The sorted, distinct modules of `callables` (stage functions, external loaders)."""
    return tuple(sorted({m for m in map(callable_module, callables) if m is not None}))


def start_method() -> str:
    return "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"


@contextmanager
def single_thread_environment() -> Iterator[None]:
    """Set the thread-count variables while worker processes start, then restore the driver's."""
    saved = {name: os.environ.get(name) for name in THREAD_VARS}
    os.environ.update({name: "1" for name in THREAD_VARS})
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


class WorkerPool:
    """The process pool of one run: `start()` early, `open(n)` when the plan is known, `close()` at the end.

    `started_at` is when the pool was asked for, `ready_at` when its first worker had started (after
    the preloaded imports) and could take a task; both are `time.time()` stamps for the run summary.
    """

    def __init__(self, modules: Iterable[str]) -> None:
        self.modules = tuple(modules)
        self.method = start_method()
        self.started_at: float | None = None
        self.ready_at: float | None = None
        self.executor: ProcessPoolExecutor | None = None
        self._context = multiprocessing.get_context(self.method)

    def start(self) -> None:
        """Launch the forkserver (non-blocking): it imports the modules while the driver plans."""
        self.started_at = time.time()
        prestart_workers(self.modules)

    def open(self, processes: int) -> ProcessPoolExecutor:
        """The executor, with at most `processes` workers; waits until one of them is up."""
        if self.started_at is None:
            self.start()
        with single_thread_environment():  # for "spawn", where each worker inherits the driver's environment
            # A forked worker inherits the *server's* environment, from whenever it started: hand it the
            # driver's as it is now, as spawn would.
            driver = (os.getpid(), process_start(os.getpid()))
            initializer = partial(initialize_worker_process,
                                  user_initializer=partial(_init_worker, dict(os.environ), driver))
            self.executor = ProcessPoolExecutor(max(1, processes), mp_context=self._context, initializer=initializer)
            try:
                pid = self.executor.submit(os.getpid).result()
            except BrokenProcessPool as exc:
                self.close()
                raise StageError(
                    f"the worker processes ({self.method}) could not start; their error is printed above. The usual "
                    "cause: a script that runs the pipeline must call it under `if __name__ == \"__main__\":` (the "
                    "workers import the main module), and the stage functions must be importable module-level "
                    "functions; scheduler=threads or sync needs neither"
                ) from exc
        self.ready_at = time.time()
        logger.debug("worker pool (%s, up to %d processes) ready in %.2f s, first worker %d",
                     self.method, processes, self.ready_at - (self.started_at or self.ready_at), pid)
        return self.executor

    def close(self) -> None:
        if self.executor is not None:
            self.executor.shutdown(wait=True, cancel_futures=True)
            self.executor = None


def prestart_workers(modules: Iterable[str]) -> None:
    """Start the forkserver the worker processes fork from, preloading `modules`, without waiting.

    A no-op where there is no forkserver or it already runs (its first preload list stays). Meant to
    be called before the driver imports those modules itself: the two imports then overlap.
    """
    if start_method() != "forkserver":
        return
    from multiprocessing import forkserver

    # "__main__" first: spawn would re-import it too, and a child forked from a server that has it
    # need not run the main module again.
    multiprocessing.get_context("forkserver").set_forkserver_preload(["__main__", *modules])
    before = _server_pid()
    with single_thread_environment():
        forkserver.ensure_running()
    started = _server_pid()
    if started is not None and started != before:
        atexit.register(_stop_server, started)


def _server_pid() -> int | None:
    from multiprocessing import forkserver

    pid = getattr(forkserver._forkserver, "_forkserver_pid", None)  # no public accessor
    return pid if isinstance(pid, int) else None


def _stop_server(pid: int) -> None:
    """At the driver's exit: end the server at once. Left alone it would notice the exit and shut its
    interpreter down (torch and all, most of a second) while holding the driver's stdout and stderr,
    so that a pipe reading them (`| tee`, a CI log) waits for it. Its workers are gone already."""
    if _server_pid() == pid:
        try:
            os.kill(pid, signal.SIGTERM)
        except OSError:
            pass


def _init_worker(environ: Mapping[str, str], driver: tuple[int, str]) -> None:
    """Worker initializer: the driver's environment (thread variables at 1), one torch thread, and the
    watchdog that ends the worker when the driver is gone."""
    os.environ.clear()
    os.environ.update(environ)
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != 1:
        torch.set_num_threads(1)
    watch_driver(*driver)


def watch_driver(pid: int, start: str, interval_s: float = WATCH_INTERVAL_S) -> threading.Thread:
    """Start a daemon thread that ends this process (`os._exit`, no clean-up: the driver that would
    use its results is gone) once process `pid`, started at `start`, no longer runs."""
    def watch() -> None:
        while process_alive(pid, start):
            time.sleep(interval_s)
        os._exit(ORPHAN_EXIT_CODE)

    thread = threading.Thread(target=watch, name="superflow-driver-watch", daemon=True)
    thread.start()
    return thread


def pool_modules(stages: Iterable[Any], externals: Mapping[str, Any]) -> tuple[str, ...]:
    """What the workers of a run import: the modules of its stage functions and external loaders."""
    return worker_modules([*(s.run for s in stages), *(e.load for e in externals.values())])
