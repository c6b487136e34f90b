"""A serial port in use (issue 12, class 10): opening a real pty that another process holds with pyserial's
exclusive lock (flock, refused with EAGAIN, "Resource temporarily unavailable") says the port is in use and which
process (pid and command name) holds it, as `fuser` would find it: its lock in /proc/locks, else a link to the
port under /proc/PID/fd."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import serial

from coactbench.devices.serial import port as port_module
from coactbench.devices.serial.port import SerialPort, port_holders
from coactbench.devices.serial.sri import SriM8128
from coactbench.devices.serial.usm import CoactUsm
from coactbench.errors import DeviceError

# a child that opens the port (exclusively: pyserial's flock; or plainly) and keeps it until its stdin closes
HOLD = """
import sys, serial
if sys.argv[2] == "exclusive":
    s = serial.Serial(sys.argv[1], exclusive=True)
else:
    f = open(sys.argv[1], "rb", buffering=0)
print("holding", flush=True)
sys.stdin.read()
"""


@pytest.fixture
def pty_path():
    """A real pseudo-terminal: its slave's path (both ends stay open in this process)."""
    master, slave = os.openpty()
    yield os.ttyname(slave)
    os.close(slave)
    os.close(master)


class Holder:
    def __init__(self, path: str, how: str):
        self.proc = subprocess.Popen(
            [sys.executable, "-c", HOLD, path, how], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        assert self.proc.stdout is not None and self.proc.stdout.readline().strip() == "holding"
        self.pid = self.proc.pid
        self.comm = Path(f"/proc/{self.pid}/comm").read_text().strip()

    def release(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait(timeout=60)
        assert self.proc.stdout is not None
        self.proc.stdout.close()


@pytest.fixture
def hold():
    made: list[Holder] = []

    def start(path: str, how: str = "exclusive") -> Holder:
        made.append(Holder(path, how))
        return made[-1]

    yield start
    for h in made:
        if h.proc.poll() is None:
            h.release()


def test_pyserials_exclusive_lock_is_refused_with_eagain(pty_path, hold):
    """What the message explains: the bare error another exclusive open of a held port gets."""
    hold(pty_path)
    with pytest.raises(serial.SerialException) as caught:
        serial.Serial(pty_path, exclusive=True)
    assert caught.value.errno == 11 and "Resource temporarily unavailable" in str(caught.value)


def test_a_port_held_by_another_process_names_its_pid_and_command(pty_path, hold):
    holder = hold(pty_path)
    assert port_holders(pty_path) == [(holder.pid, holder.comm)]
    with pytest.raises(DeviceError) as caught:
        SerialPort(pty_path, 115200, "USM board")
    message = str(caught.value)
    assert message == (
        f"USM board: cannot open {pty_path} at 115200 baud (the port is in use: pid {holder.pid} "
        f"({holder.comm}) holds it; close that program first)"
    )
    assert "temporarily unavailable" not in message and "\n" not in message
    # the same through both drivers
    with pytest.raises(DeviceError, match=rf"^USM board: cannot open {pty_path} .*in use: pid {holder.pid} \("):
        CoactUsm(pty_path)
    with pytest.raises(DeviceError, match=rf"^force sensor: cannot open {pty_path} .*in use: pid {holder.pid} \("):
        SriM8128(pty_path)
    # once the other program lets go, the port opens
    holder.release()
    assert port_holders(pty_path) == []
    SerialPort(pty_path, 115200, "USM board").close()


def test_a_port_held_by_this_process_says_so(pty_path):
    first = SerialPort(pty_path, 115200, "USM board")
    try:
        with pytest.raises(DeviceError, match=rf"in use: pid {os.getpid()} \([^)]*, this process\) holds it"):
            SerialPort(pty_path, 115200, "force sensor")
    finally:
        first.close()


def test_a_port_open_without_a_lock_is_found_by_its_fd_link(pty_path, hold):
    """No lock to go by: the processes with the port open are found as fuser finds them (not this one,
    which has the pty open itself)."""
    a = hold(pty_path, "plain")
    b = hold(pty_path, "plain")
    assert port_holders(pty_path) == sorted([(a.pid, a.comm), (b.pid, b.comm)])
    # their names in the message (an EBUSY open, as a tty set TIOCEXCL gives a non-root user, reads the same)
    reason = port_module.in_use_reason(pty_path)
    assert f"pid {min(a.pid, b.pid)} (" in reason and f"pid {max(a.pid, b.pid)} (" in reason and "hold it" in reason


def test_no_visible_holder_still_says_the_port_is_in_use(pty_path, monkeypatch):
    monkeypatch.setattr(port_module, "port_holders", lambda port: [])
    reason = port_module.in_use_reason(pty_path)
    assert reason.startswith("the port is in use by another program, which this user cannot see")


def test_proc_locks_lines_are_read_as_the_kernel_writes_them(tmp_path, pty_path):
    """A granted lock on the port's inode counts; a waiter (`->`), another file and a garbled line do not."""
    st = os.stat(pty_path)
    here = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    other = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino + 1}"
    (tmp_path / "locks").write_text(
        f"1: FLOCK  ADVISORY  WRITE 4242 {here} 0 EOF\n"
        f"1: -> FLOCK  ADVISORY  WRITE 4343 {here} 0 EOF\n"
        f"2: POSIX  ADVISORY  WRITE 4444 {other} 0 EOF\n"
        "3: garbled\n"
        f"4: OFDLCK ADVISORY  READ  -1 {here} 0 EOF\n"
    )
    (tmp_path / "4242").mkdir()
    (tmp_path / "4242" / "comm").write_text("minicom\n")
    assert port_holders(pty_path, proc=str(tmp_path)) == [(4242, "minicom")]


def test_a_missing_port_keeps_the_systems_reason():
    with pytest.raises(DeviceError, match=r"^USM board: cannot open /nonexistent/tty at 115200 baud \(\[Errno 2\]"):
        SerialPort("/nonexistent/tty", 115200, "USM board")


# a child (root) that opens the port and sets TIOCEXCL on it: other opens fail with EBUSY unless privileged
EXCL = """
import fcntl, sys, termios
f = open(sys.argv[1], "rb", buffering=0)
fcntl.ioctl(f.fileno(), termios.TIOCEXCL)
print("holding", flush=True)
sys.stdin.read()
"""
# opens the port as an unprivileged user: the holder's /proc/PID/fd is not readable to it
AS_USER = """
import os, sys
from coactbench.devices.serial.port import SerialPort
from coactbench.errors import DeviceError
path, uid, gid = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
os.setgroups([])
os.setgid(gid)
os.setuid(uid)
try:
    SerialPort(path, 115200, "USM board")
except DeviceError as exc:
    print(exc)
else:
    print("opened")
"""


def test_a_tty_held_exclusively_by_a_process_this_user_cannot_see(pty_path):
    """TIOCEXCL (EBUSY for everyone but root), the holder another user's: in use, and who is not known."""
    import pwd

    if os.geteuid() != 0:
        pytest.skip("needs root: to give the pty to an unprivileged user and run the open as that user")
    try:
        user = pwd.getpwnam("nobody")
    except KeyError:
        pytest.skip("no `nobody` user to open the port as")
    os.chown(pty_path, user.pw_uid, user.pw_gid)
    holder = subprocess.Popen(
        [sys.executable, "-c", EXCL, pty_path], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "holding"
        args = [pty_path, str(user.pw_uid), str(user.pw_gid)]
        out = subprocess.run([sys.executable, "-c", AS_USER, *args], capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip() == (
            f"USM board: cannot open {pty_path} at 115200 baud (the port is in use by another program, which this "
            f"user cannot see; close the program that has it open (`fuser -v PORT` as root names it))"
        )
        # root sees it: the holder has the port open (no lock to go by)
        assert port_holders(pty_path) == [(holder.pid, Path(f"/proc/{holder.pid}/comm").read_text().strip())]
    finally:
        assert holder.stdin is not None
        holder.stdin.close()
        holder.wait(timeout=60)
        holder.stdout.close()
