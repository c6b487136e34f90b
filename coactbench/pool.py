"""Process pools for work spread over files or points: a fork server with single-threaded BLAS.

`sweep` runs its points on `process_pool`; `analyze` and `catalog index` read and analyse files on
`map_in_order`, which gives the results in the order of the inputs, as a loop would, and runs the
loop itself when there is one job, one item, or a pool that cannot start. The workers only compute:
whatever writes (analysis files, the catalog's database) stays in the calling process, in order.
"""

from __future__ import annotations

import os
import re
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
    the workers inherit, and deaf to Ctrl-C; this process's own environment, handler and signal mask
    are left as they were.

    Ctrl-C is the calling process's to handle: it stops handing out work, and a worker finishes the
    item it holds. A terminal sends it to the whole process group, and a server that got it while
    importing its preload printed a traceback over the caller's one line. An ignored signal stays
    ignored through fork and exec (and Python then installs no KeyboardInterrupt handler), so the
    server is started while this process ignores SIGINT; its workers inherit that until a run takes
    the signal over (runner: StopRequests). Meanwhile SIGINT is blocked here too: on Linux a blocked
    signal is kept pending even while ignored, so a Ctrl-C pressed during the start is not lost but
    reaches this process's own handler once both are restored."""
    from multiprocessing import forkserver, resource_tracker

    # the server's start starts the resource tracker first, and that start unblocks SIGINT when it is done
    # (it blocks it to keep the tracker deaf): started before, it is left out of the window below
    resource_tracker.ensure_running()
    saved = {name: os.environ.get(name) for name in ONE_THREAD}
    os.environ.update(dict.fromkeys(ONE_THREAD, "1"))
    # only the main thread may set a handler (map_in_order, whose pool starts on a thread, warms the server
    # up from its caller's thread first; its workers ignore Ctrl-C by their initializer besides)
    deaf = threading.current_thread() is threading.main_thread()
    if deaf:
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        forkserver.ensure_running()
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
        if deaf:  # last: a Ctrl-C held meanwhile is raised as the mask is restored
            signal.signal(signal.SIGINT, handler if handler is not None else signal.default_int_handler)
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)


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


# what a sweep's point imports (sweep.run_point): the fork server loads it once, before it forks the workers
POINT_PRELOAD = (
    "coactbench.backends",
    "coactbench.kinds",
    "coactbench.protocol",
    "coactbench.runner",
    "coactbench.storage",
)
# what a worker drawing a report's run section imports (report.build._section), and from how many runs on `report`
# draws them on a process per core without --jobs: a section takes 0.3-0.8 s, and the fork server first imports
# matplotlib and scipy (about 2 s, beside the command's own imports)
SECTION_PRELOAD = ("coactbench.report.build", "coactbench.kinds", "matplotlib.backends.backend_svg", "scipy.signal")
SECTIONS_POOL_FROM = 8


def section_jobs(jobs: int | None, n_runs: int) -> int:
    """The processes a report of n_runs runs draws its sections on: `jobs` as asked, else (None) one per core
    from SECTIONS_POOL_FROM runs on and one below."""
    if jobs is not None:
        return jobs
    return default_jobs() if n_runs >= SECTIONS_POOL_FROM else 1


# the kinds whose protocols expand into points (Kind.points), named here so that `coactbench run` can start a
# sweep's fork server before it imports anything of its own (tests/test_pool.py holds this to the registry)
SWEEP_KINDS = ("z_width",)
_KIND_LINE = re.compile(r"""^kind:[ \t]*["']?([A-Za-z_][A-Za-z0-9_]*)""", re.MULTILINE)


def protocol_kind(path: str) -> str | None:
    """The `kind:` a protocol file names at its top level, by a look at its text (no YAML parser, no
    validation: that is the protocol loader's); None if the file cannot be read or names none."""
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read(1 << 20)
    except (OSError, UnicodeDecodeError):
        return None
    match = _KIND_LINE.search(text)
    return match.group(1) if match else None


def warm_up_for_sweep(protocol_path: str) -> bool:
    """Start the fork server for a sweep's points now if the protocol is a sweep's, so that it imports what a
    point needs while this process imports the same for itself (they took turns: about 0.5 s of the 6 s a
    24-point grid took on two workers). A guess at worst: a wrong one starts a server that is not used, or
    leaves the start to the sweep as before. Returns whether it started one."""
    if protocol_kind(protocol_path) not in SWEEP_KINDS:
        return False
    warm_up(POINT_PRELOAD)
    return True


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


# an item's state in map_in_order: nobody has it yet (None), this process computes it (_HERE), the pool
# thread is handing it to the pool (_SUBMITTING), or the pool has it (its Future)
_HERE = "here"
_SUBMITTING = "submitting"


def map_in_order(
    fn: Callable[[T], R],
    items: Sequence[T],
    *,
    jobs: int,
    preload: Sequence[str] = (),
    costs: Sequence[float] | None = None,
    here: Sequence[bool] | None = None,
) -> Generator[R, None, None]:
    """fn over items, yielded in the items' order, on up to `jobs` worker processes.

    The pool is handed the items costliest first (`costs`: an estimate of each, in any unit; by
    default the items' order), so that a long item is not started last while the other workers
    idle. While the pool starts (its fork server imports `preload`, then forks the workers), this
    process computes items itself, the cheapest first, from those that `here` allows (by default
    any): e.g. only the items that need none of the imports the server preloads, which this process
    would otherwise pay for beside it. The pool is started on a thread, since handing it its first
    items waits until the server has imported `preload`; this process does not wait with it.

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
    try:
        from concurrent.futures.process import BrokenProcessPool
    except ImportError:  # the library cannot be read: no pool can start either
        yield from map(fn, items)
        return
    n = len(items)
    order = list(range(n)) if costs is None else sorted(range(n), key=lambda i: -costs[i])  # stable
    allowed = [True] * n if here is None else [bool(h) for h in here]
    task = _InDirectory(fn, os.getcwd())
    lock = threading.Lock()
    state: list[Any] = [None] * n
    started = threading.Event()  # the pool has handed back a result: its workers run
    pools: list[cf.ProcessPoolExecutor] = []

    def _done(fut: cf.Future) -> None:
        if not fut.cancelled():
            started.set()

    def _start_pool() -> None:
        """On the pool's thread: start the pool and hand it every item this process has not taken. An item
        it cannot hand over (no worker could be started) stays nobody's: this process computes it."""
        try:
            pool = process_pool(min(jobs, n), preload, initializer=_ignore_interrupts)
        except (OSError, ImportError):
            return
        pools.append(pool)
        for i in order:
            with lock:
                if state[i] is not None:
                    continue
                state[i] = _SUBMITTING
            try:
                fut = pool.submit(task, items[i])
            except (OSError, EOFError, BrokenProcessPool, RuntimeError):
                with lock:
                    state[i] = None
                return
            fut.add_done_callback(_done)
            with lock:
                state[i] = fut

    warm_up(preload)  # the server's start itself is quick, and from here (the main thread) it starts deaf to Ctrl-C
    starter = threading.Thread(target=_start_pool, name="coactbench-pool-start", daemon=True)
    starter.start()
    here_done: dict[int, tuple[bool, Any]] = {}  # index -> (ok, its result or the exception it raised)

    def _compute_here(i: int) -> None:
        try:
            here_done[i] = (True, fn(items[i]))
        except Exception as exc:  # raised in its turn, after the items before it
            here_done[i] = (False, exc)

    def _take_one() -> bool:
        """Compute here the cheapest item that `here` allows and the pool has not begun; False if none is left."""
        for j in reversed(order):
            if not allowed[j]:
                continue
            with lock:
                s = state[j]
                if s is None or (not isinstance(s, str) and s.cancel()):
                    state[j] = _HERE
                else:
                    continue
            _compute_here(j)
            return True
        return False

    try:
        broken = False
        for i in range(n):
            while not started.is_set() and _take_one():
                pass
            if state[i] is not _HERE and not broken:
                starter.join()  # every item the pool is to have, handed over
                s = state[i]
                if s is None:  # the pool could not take it: here, as it could not take those after it
                    state[i] = _HERE
                elif s is not _HERE:
                    try:
                        value = s.result()
                    except BrokenProcessPool:  # a worker died or never started: this item (and the rest) here
                        broken = True
                    else:
                        yield value
                        continue
            if i not in here_done:
                _compute_here(i)
            ok, value = here_done.pop(i)
            if not ok:
                raise value
            yield value
    finally:
        starter.join()
        for pool in pools:
            pool.shutdown(wait=True, cancel_futures=True)
