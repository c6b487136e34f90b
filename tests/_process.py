"""What the tests of a command's Ctrl-C share: the terminal's SIGINT, sent as the command's fork server appears."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path


def interrupt_as_the_fork_server_appears(cmd: list[str], timeout_s: float = 120.0) -> tuple[int, str]:
    """Start cmd in a session of its own and send its whole process group SIGINT (as a terminal's Ctrl-C
    does) as soon as its second child exists: the resource tracker is started first, then the fork server,
    which is importing its preload while the command imports its own. Returns (exit code, stderr)."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
    deadline = time.monotonic() + 60
    while proc.poll() is None and time.monotonic() < deadline and len(children.read_text().split()) < 2:
        time.sleep(0.002)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=timeout_s)
    return proc.returncode, err
