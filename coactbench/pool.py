"""Process pools for work spread over files or points: a fork server with single-threaded BLAS.

`sweep` runs its points on `process_pool`; `analyze` and `catalog index` read and analyse files on
`map_in_order`, which gives the results in the order of the inputs, as a loop would, and runs the
loop itself when there is one job, one item, or a pool that cannot start. The workers only compute:
whatever writes (analysis files, the catalog's database) stays in the calling process, in order.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable, Generator, Sequence
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    import concurrent.futures as cf

T = TypeVar("T")
R = TypeVar("R")

# BLAS thread pools in the workers: a point's matrices are 2x2 to 5x5, and an idle OpenBLAS thread
# spins on the other core, so two workers each ran at half speed (a 24-point grid: 1.03x on 2 workers)
ONE_THREAD = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def default_jobs() -> int:
    """One job per core."""
    return max(1, os.cpu_count() or 1)


def start_fork_server_single_threaded() -> None:
    """Start the fork server (if it is not running) with single-threaded BLAS in its environment, which
    the workers inherit; this process's own environment is left as it was."""
    from multiprocessing import forkserver

    saved = {name: os.environ.get(name) for name in ONE_THREAD}
    os.environ.update(dict.fromkeys(ONE_THREAD, "1"))
    try:
        forkserver.ensure_running()
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def warm_up(preload: Sequence[str] = ()) -> None:
    """Start the fork server now, so that it imports `preload` while this process does other work (a
    pool made later forks its workers at once). Nothing is raised: a server that cannot start is found
    out, and worked around, when a pool is made."""
    try:
        import multiprocessing

        context = multiprocessing.get_context("forkserver")
        if preload:
            context.set_forkserver_preload(list(preload))
        start_fork_server_single_threaded()
    except (OSError, ValueError, ImportError):
        pass


def process_pool(
    workers: int, preload: Sequence[str] = (), initializer: Callable[[], None] | None = None
) -> cf.ProcessPoolExecutor:
    """A pool of `workers` processes forked by the fork server: a clean worker per process (no inherited
    threads or signal handlers), as on macOS's spawn; the server imports `preload` once (when it starts),
    so that each worker is forked with them loaded instead of paying the imports itself. The server and
    its workers keep the current directory and environment of the moment the server started."""
    import concurrent.futures as cf
    import multiprocessing

    context = multiprocessing.get_context("forkserver")
    if preload:
        context.set_forkserver_preload(list(preload))
    start_fork_server_single_threaded()
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=initializer)


def _ignore_interrupts() -> None:
    """In a worker: Ctrl-C is the calling process's to handle (it stops handing out work); a worker
    finishes the item it holds instead of printing a traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class _InDirectory:
    """fn(item), called in the caller's current directory (a worker starts in the fork server's), so
    that relative paths mean what they meant to the caller and messages name them the same way."""

    def __init__(self, fn: Callable[[Any], Any], cwd: str):
        self.fn, self.cwd = fn, cwd

    def __call__(self, item: Any) -> Any:
        if os.getcwd() != self.cwd:
            os.chdir(self.cwd)
        return self.fn(item)


def map_in_order(
    fn: Callable[[T], R], items: Sequence[T], *, jobs: int, preload: Sequence[str] = ()
) -> Generator[R, None, None]:
    """fn over items, yielded in the items' order, on up to `jobs` worker processes.

    While the pool starts (its fork server and workers import what they need), this process computes
    the last items itself, so a pool never makes the work slower than the loop by more than a little.
    `fn` must be a module-level function whose items and results pickle, and which only reads: an
    item may be computed again here when the pool breaks, and the items after the point where the
    caller stops iterating are computed (or cancelled) but their results dropped. An exception that
    fn raises comes out when its item's turn comes, as in a loop. With one job or one item, or when
    no worker process can be started (e.g. after a change of user, the interpreter and its library can
    no longer be read), it is that loop, in this process.
    """
    items = list(items)
    if jobs <= 1 or len(items) <= 1:
        yield from map(fn, items)
        return
    task = _InDirectory(fn, os.getcwd())
    futures: list[cf.Future] = []
    try:
        from concurrent.futures.process import BrokenProcessPool

        pool = process_pool(min(jobs, len(items)), preload, initializer=_ignore_interrupts)
    except (OSError, ImportError):
        yield from map(fn, items)
        return
    try:
        try:
            futures = [pool.submit(task, item) for item in items]
        except (OSError, EOFError, BrokenProcessPool, RuntimeError):
            futures = []  # no worker could be started: the loop here does it all
        # until the pool hands back its first result (its workers are still being started and importing),
        # this process takes items from the end, those the pool would have come to last
        started = threading.Event()

        def _done(fut: cf.Future) -> None:
            if not fut.cancelled():
                started.set()

        for fut in futures:
            fut.add_done_callback(_done)
        here: dict[int, tuple[bool, Any]] = {}  # index -> (ok, its result or the exception it raised)
        back = len(futures) - 1
        for i, item in enumerate(items):
            while not started.is_set() and back > i and futures[back].cancel():
                try:
                    here[back] = (True, fn(items[back]))
                except Exception as exc:  # raised in its turn, after the items before it
                    here[back] = (False, exc)
                back -= 1
            if i in here:
                ok, value = here.pop(i)
                if not ok:
                    raise value
                yield value
                continue
            if i >= len(futures):
                yield fn(item)
                continue
            try:
                result = futures[i].result()
            except BrokenProcessPool:  # a worker died or never started: this item (and the rest) here
                futures = futures[:i]
                result = fn(item)
            yield result
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
