"""Ctrl-C and SIGTERM as requests that a loop polls, not exceptions raised wherever they land.

A KeyboardInterrupt raised asynchronously can land inside a weakref callback or a finaliser,
where Python prints "Exception ignored" and swallows it: the run then carries on and exits 0.
So while a run (or the emulator) is going, the first SIGINT or SIGTERM only records why it
should stop; the loop looks at `reason` once per tick and stops through its normal safe path.
A second Ctrl-C raises KeyboardInterrupt at once, for a loop that no longer answers, unless
the run is already finishing (`finishing()`): the safe stop and the closing of the file are
never cut short.
"""
from __future__ import annotations

import signal
import threading
from types import FrameType, TracebackType

_REASONS = {signal.SIGINT: "interrupted by the user (Ctrl-C)", signal.SIGTERM: "terminated (SIGTERM)"}


class StopRequests:
    """Context manager: while inside, SIGINT and SIGTERM set `reason` instead of raising.

    Outside the main thread signals cannot be handled, so it does nothing there and `reason`
    stays None.
    """

    def __init__(self) -> None:
        self.reason: str | None = None
        self._old: dict[int, object] = {}
        self._finishing = False

    def finishing(self) -> None:
        """From now on signals are only recorded: what follows must run to its end."""
        self._finishing = True

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.reason is not None and signum == signal.SIGINT and not self._finishing:
            raise KeyboardInterrupt
        if self.reason is None:
            self.reason = _REASONS[signum]

    def __enter__(self) -> "StopRequests":
        if threading.current_thread() is threading.main_thread():
            for signum in _REASONS:
                self._old[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        for signum, old in self._old.items():
            signal.signal(signum, old)
        self._old.clear()
