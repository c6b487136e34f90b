"""ExpectedPeer: a scripted fake device on a real pty, in the style of PyMeasure's expected_protocol.

The test lists the exact bytes the host must send and the exact bytes the device answers;
the peer runs on the master side of a real pseudo-terminal, so the driver under test goes
through pyserial and the kernel's tty layer as it does with a real port. Any difference,
any missing or extra byte fails the test.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty


class ExpectedPeer:
    """A fake device: for each (expected, reply) it waits for exactly `expected`, then writes `reply`.

    `reply` may be bytes, None (stay silent) or a list of (delay_s, bytes) chunks.
    """

    def __init__(self, exchanges, timeout_s: float = 2.0):
        self.exchanges = list(exchanges)
        self.timeout_s = timeout_s
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self.failures: list[str] = []
        self.done = 0
        self.extra = b""
        self._buf = bytearray()
        self._finish = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> "ExpectedPeer":
        self._thread.start()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self._finish.set()
        self._thread.join(timeout=5)
        os.close(self.master)
        os.close(self.slave)
        if exc_type is None:
            self.check()

    def check(self) -> None:
        assert not self.failures, "\n".join(self.failures)
        assert self.done == len(self.exchanges), (
            f"the host stopped after {self.done} of {len(self.exchanges)} exchanges; "
            f"next expected {self.exchanges[self.done][0]!r}, got {bytes(self._buf)!r}")
        assert not self.extra, f"the host sent unexpected bytes after the script: {self.extra!r}"

    def _read(self, deadline: float) -> bool:
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        ready, _, _ = select.select([self.master], [], [], min(left, 0.05))
        if ready:
            try:
                self._buf += os.read(self.master, 4096)
            except OSError:
                return False
        return True

    def _run(self) -> None:
        for expected, reply in self.exchanges:
            deadline = time.monotonic() + self.timeout_s
            while len(self._buf) < len(expected) and self._read(deadline):
                pass
            got = bytes(self._buf[:len(expected)])
            if got != expected:
                self.failures.append(f"exchange {self.done + 1}: expected {expected!r}, got {bytes(self._buf)!r}")
                return
            del self._buf[:len(expected)]
            chunks = [(0.0, reply)] if isinstance(reply, (bytes, type(None))) else reply
            for delay, data in chunks:
                if delay:
                    time.sleep(delay)
                if data:
                    os.write(self.master, data)
            self.done += 1
        # whatever arrives after the script (while the test still runs, and a little after) is unexpected
        while not self._finish.is_set():
            self._read(time.monotonic() + 0.05)
        self._read(time.monotonic() + 0.05)
        self.extra = bytes(self._buf)
