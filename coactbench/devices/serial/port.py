"""A thin wrapper over one pyserial port: non-blocking reads, and every failure as a DeviceError.

Both drivers talk to their device through this: the port is opened non-blocking
(timeout 0) and waits are done with select on its file descriptor, so a driver's deadline
is exact and each read takes whatever bytes have arrived (pyserial's readline would read
one byte per system call). A port that vanishes (USB unplugged, the emulator's pty closed)
shows as an error on read or write; it becomes one DeviceError sentence naming the port.

The drivers measure their deadlines on the port's own clock (`SerialPort.monotonic`, the
system's monotonic clock), and take either a device path or an already open port: anything
with SerialPort's attributes and methods will do, such as the tests' in-memory peer, whose
clock moves only when the driver waits for bytes that are not coming.
"""

from __future__ import annotations

import errno
import os
import select
import time

import serial

from ...errors import DeviceError


class SerialPort:
    """One open serial port of a device; `what` names the device in error messages."""

    monotonic = staticmethod(time.monotonic)  # the clock the drivers' deadlines are measured on

    def __init__(self, port: str, baud: int, what: str):
        self.port = port
        self.baud = int(baud)
        self.what = what
        self.closed = False
        try:
            self.ser = serial.Serial(port, self.baud, timeout=0, write_timeout=1.0, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            reason = in_use_reason(port) if getattr(exc, "errno", None) in IN_USE_ERRNOS else _reason(exc)
            raise DeviceError(f"{what}: cannot open {port} at {self.baud} baud ({reason})") from None
        self.fd = self.ser.fileno()

    def write(self, data: bytes) -> None:
        try:
            self.ser.write(data)
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"the {self.what} on {self.port} is gone (write failed: {_reason(exc)})") from None

    def read_available(self, wait_s: float = 0.0) -> bytes:
        """The bytes that have arrived, waiting up to wait_s for the first one (b"" if none came)."""
        try:
            ready, _, _ = select.select([self.fd], [], [], max(wait_s, 0.0))
            if not ready:
                return b""
            # a vanished device is "readable" with nothing to read: pyserial raises on it
            return self.ser.read(max(self.ser.in_waiting, 1))
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceError(f"the {self.what} on {self.port} is gone (read failed: {_reason(exc)})") from None

    def discard_input(self, quiet_s: float = 0.0) -> int:
        """Drop whatever is waiting (stale replies of an earlier session); returns how many bytes."""
        n = 0
        deadline = self.monotonic() + quiet_s
        while True:
            chunk = self.read_available(max(0.0, deadline - self.monotonic()))
            if not chunk:
                return n
            n += len(chunk)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            try:
                self.ser.close()
            except Exception:  # closing a vanished port may fail; there is nothing left to do
                pass


def open_port(port, baud: int, what: str):
    """A device path opened as a SerialPort; an already open port (an object, not a path) as it is."""
    if isinstance(port, (str, os.PathLike)):
        return SerialPort(os.fspath(port), baud, what)
    return port


# another program has the port: its exclusive lock (flock, as pyserial's exclusive=True takes) refuses ours
# with EAGAIN ("Resource temporarily unavailable"); a tty it set TIOCEXCL on refuses the open with EBUSY
IN_USE_ERRNOS = frozenset({errno.EAGAIN, errno.EWOULDBLOCK, errno.EBUSY})


def in_use_reason(port: str) -> str:
    """Why a port in use cannot be opened, naming the processes that hold it when /proc shows them."""
    found = port_holders(port)
    if not found:
        return (
            "the port is in use by another program, which this user cannot see; "
            "close the program that has it open (`fuser -v PORT` as root names it)"
        )
    me = os.getpid()
    names = ", ".join(f"pid {pid} ({comm}{', this process' if pid == me else ''})" for pid, comm in found)
    return f"the port is in use: {names} {'holds' if len(found) == 1 else 'hold'} it; close that program first"


def port_holders(port: str, proc: str = "/proc") -> list[tuple[int, str]]:
    """The processes holding `port` as (pid, command name), as `fuser` finds them: those with a lock on it
    (/proc/locks), else those with it open (a link to it under /proc/PID/fd), other than this process.
    Empty when /proc shows none (another user's processes are not readable unless root)."""
    try:
        st = os.stat(port)
    except OSError:
        return []
    pids = _lock_holders(proc, st.st_dev, st.st_ino) or _open_holders(proc, os.path.realpath(port))
    return [(pid, _command_name(proc, pid)) for pid in sorted(pids)]


def _lock_holders(proc: str, dev: int, ino: int) -> set[int]:
    """Pids holding a granted lock on the file (dev, ino): /proc/locks lines such as
    `1: FLOCK  ADVISORY  WRITE 4242 00:1a:3 0 EOF` (major:minor in hex, the inode in decimal);
    a waiter's line (`1: -> FLOCK ...`) holds nothing."""
    try:
        with open(os.path.join(proc, "locks"), encoding="utf-8", errors="replace") as f:
            lines = f.read().splitlines()
    except OSError:
        return set()
    pids: set[int] = set()
    for line in lines:
        parts = line.split()
        if len(parts) < 6 or parts[1] == "->":
            continue
        try:
            pid = int(parts[4])
            major, minor, inode = parts[5].split(":")
            same = (int(major, 16), int(minor, 16), int(inode)) == (os.major(dev), os.minor(dev), ino)
        except ValueError:
            continue
        if same and pid > 0:
            pids.add(pid)
    return pids


def _open_holders(proc: str, target: str) -> set[int]:
    me = os.getpid()
    pids: set[int] = set()
    try:
        entries = os.listdir(proc)
    except OSError:
        return pids
    for name in entries:
        if not name.isdigit() or int(name) == me:
            continue
        fd_dir = os.path.join(proc, name, "fd")
        try:
            fds = os.listdir(fd_dir)
        except OSError:  # gone, or another user's
            continue
        for fd in fds:
            try:
                if os.readlink(os.path.join(fd_dir, fd)) == target:
                    pids.add(int(name))
                    break
            except OSError:
                continue
    return pids


def _command_name(proc: str, pid: int) -> str:
    try:
        with open(os.path.join(proc, str(pid), "comm"), encoding="utf-8", errors="replace") as f:
            return f.read().strip() or "?"
    except OSError:
        return "?"


def _reason(exc: BaseException) -> str:
    text = str(exc).strip() or exc.__class__.__name__
    # pyserial wraps errno texts as "[Errno 2] could not open port X: [Errno 2] No such file..."
    if "[Errno" in text:
        text = text[text.rfind("[Errno") :]
    return text
