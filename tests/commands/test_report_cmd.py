"""`coactbench report` as a user meets it: which runs, where the file goes, exit codes, one-line errors."""

from __future__ import annotations

import contextlib
import json
import os
import pwd
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from coactbench.cli import main
from coactbench.storage import analysis_path
from tests.conftest import PROTOCOLS


@pytest.fixture()
def step_copy(tmp_path, example_run) -> Path:
    """A fresh copy of the step example run in <tmp>/runs/, not analysed."""
    folder = tmp_path / "runs"
    folder.mkdir()
    target = folder / "step.h5"
    shutil.copyfile(example_run("step"), target)
    return target


def _error_line(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


def test_run_without_analysis_is_refused_with_one_line(step_copy, tmp_path, capsys):
    out = tmp_path / "r.html"
    assert main(["report", str(step_copy), "-o", str(out)]) == 2
    line = _error_line(capsys.readouterr().err)
    assert str(step_copy) in line and "coactbench analyze" in line and "first" in line
    assert not out.exists()


def test_stale_analysis_is_refused(step_copy, tmp_path, capsys):
    assert main(["analyze", str(step_copy)]) in (0, 3)
    doc = json.loads(analysis_path(step_copy).read_text())
    doc["samples_sha256"] = "0" * 64
    analysis_path(step_copy).write_text(json.dumps(doc))
    capsys.readouterr()
    assert main(["report", str(step_copy), "-o", str(tmp_path / "r.html")]) == 2
    line = _error_line(capsys.readouterr().err)
    assert "other samples" in line and "coactbench analyze" in line


def test_broken_analysis_file_is_an_input_error(step_copy, tmp_path, capsys):
    analysis_path(step_copy).write_text("{not json")
    assert main(["report", str(step_copy), "-o", str(tmp_path / "r.html")]) == 2
    assert "not a readable analysis file" in _error_line(capsys.readouterr().err)


def test_no_argument_reports_every_analyzed_run_in_runs(step_copy, example_run, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["analyze", str(step_copy)]) in (0, 3)
    other = tmp_path / "runs" / "wall.h5"
    shutil.copyfile(example_run("wall"), other)  # not analysed: left out, with a note
    capsys.readouterr()
    assert main(["report"]) == 0
    captured = capsys.readouterr()
    report = tmp_path / "runs" / "report.html"
    assert report.exists() and "wrote runs/report.html" in captured.out
    assert "wall.h5 left out" in captured.err and "coactbench analyze" in captured.err
    page = report.read_text(encoding="utf-8")
    assert "step-response" in page and "wall-10deg" not in page


def test_a_folder_named_alone_is_reported_as_runs_is(step_copy, tmp_path, capsys):
    folder = step_copy.parent
    assert main(["report", str(folder)]) == 2
    assert _error_line(capsys.readouterr().err) == (
        f"error: {folder}: no run there has a current analysis; run `coactbench analyze {folder}` first"
    )
    assert main(["analyze", str(folder)]) in (0, 3)
    capsys.readouterr()
    assert main(["report", str(folder)]) == 0
    assert f"wrote {folder / 'report.html'}" in " ".join(capsys.readouterr().out.split())
    assert "step-response" in (folder / "report.html").read_text(encoding="utf-8")


def test_no_argument_and_nothing_analyzed(step_copy, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["report"]) == 2
    assert "coactbench analyze" in _error_line(capsys.readouterr().err)


def test_no_runs_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["report"]) == 2
    assert "no such folder" in _error_line(capsys.readouterr().err)


def test_default_output_with_runs_given_is_report_html_here(step_copy, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    main(["analyze", str(step_copy)])
    assert main(["report", "runs/step.h5"]) == 0
    assert (tmp_path / "report.html").exists()


def test_output_into_a_missing_folder(step_copy, tmp_path, capsys):
    main(["analyze", str(step_copy)])
    capsys.readouterr()
    assert main(["report", str(step_copy), "-o", str(tmp_path / "nowhere" / "r.html")]) == 2
    assert "does not exist" in _error_line(capsys.readouterr().err)


def test_a_failed_verdict_exits_3_after_writing_the_report(tmp_path, capsys):
    text = (PROTOCOLS / "step.yaml").read_text(encoding="utf-8")
    text = text.replace("delay_s: {max: 0.010}", "delay_s: {max: 0.001}")
    assert "delay_s: {max: 0.001}" in text
    protocol = tmp_path / "strict-step.yaml"
    protocol.write_text(text, encoding="utf-8")
    run = tmp_path / "strict.h5"
    assert main(["run", str(protocol), "-o", str(run), "-q"]) == 0
    assert main(["analyze", str(run)]) == 3
    capsys.readouterr()
    out = tmp_path / "strict.html"
    assert main(["report", str(run), "-o", str(out)]) == 3
    captured = capsys.readouterr()
    assert out.exists() and "wrote" in captured.out
    assert "a limit failed" in _error_line(captured.err) and str(out) in captured.err
    page = out.read_text(encoding="utf-8")
    assert '<span class="outcome fail">FAIL</span>' in page and "At least one result failed its limit." in page


def test_an_output_that_is_a_folder_is_a_one_line_error(step_copy, tmp_path, capsys):
    assert main(["analyze", str(step_copy)]) == 0
    capsys.readouterr()
    folder = tmp_path / "out"
    folder.mkdir()
    assert main(["report", str(step_copy), "-o", str(folder)]) == 2
    line = _error_line(capsys.readouterr().err)
    assert line == f"error: {folder}: is a folder; give the report's file name, e.g. {folder / 'report.html'}"
    assert list(folder.iterdir()) == []  # nothing written, no temporary file left
    assert not list(tmp_path.glob(".out.*"))


# ---- a folder it cannot write to, a full disk (issue 12, class 4) -------------------------------------------------
# one `error:` line naming the file and the system's reason, exit 2, and nothing left behind (the write is atomic:
# a temporary file beside it, renamed over it). The helpers are shared with the export, import and calibration tests.

CLI = [sys.executable, "-m", "coactbench.cli"]
# runs a command once while privileged (so that every module it needs is loaded: the interpreter lives where an
# unprivileged user may not read), then drops to that user and runs the command under test
AS_USER = """
import json, os, sys
from coactbench.cli import main
uid, gid, warm, args = int(sys.argv[1]), int(sys.argv[2]), json.loads(sys.argv[3]), json.loads(sys.argv[4])
if warm:
    main(warm)
os.setgroups([])
os.setgid(gid)
os.setuid(uid)
assert os.geteuid() == uid
print("--- unprivileged ---", flush=True)
print("--- unprivileged ---", file=sys.stderr, flush=True)
sys.exit(main(args))
"""


def cli_env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != "COACTBENCH_DB"}  # no catalog hook


def run_unprivileged(args: list[str], warm: list[str] | None = None) -> subprocess.CompletedProcess:
    """The command as a user a chmod'ed folder refuses: this user when not root, else `nobody` (skips without)."""
    if os.geteuid() != 0:
        return subprocess.run([*CLI, *args], capture_output=True, text=True, env=cli_env())
    try:
        user = pwd.getpwnam("nobody")
    except KeyError:
        pytest.skip("running as root and there is no `nobody` user to drop to: a chmod'ed folder checks nothing")
    proc = subprocess.run(
        [sys.executable, "-c", AS_USER, str(user.pw_uid), str(user.pw_gid), json.dumps(warm or []), json.dumps(args)],
        capture_output=True,
        text=True,
        env=cli_env(),
    )
    assert "--- unprivileged ---" in proc.stderr, proc.stderr
    after = [text.split("--- unprivileged ---\n", 1)[1] for text in (proc.stdout, proc.stderr)]
    return subprocess.CompletedProcess(proc.args, proc.returncode, *after)


@contextlib.contextmanager
def shared_folder():
    """A folder an unprivileged user can reach (pytest's own tmp folders are private to root)."""
    folder = Path(tempfile.mkdtemp(prefix="coactbench-ro-"))
    folder.chmod(0o755)
    try:
        yield folder
    finally:
        for p in folder.rglob("*"):
            if p.is_dir():
                p.chmod(0o755)
        shutil.rmtree(folder)


@contextlib.contextmanager
def read_only(folder: Path):
    """folder bind-mounted read-only over itself (root's writes fail too: EROFS); skips where it cannot be."""
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("a read-only bind mount needs root and mount(8); the chmod'ed folder test covers the rest")
    if subprocess.run(["mount", "--bind", str(folder), str(folder)], capture_output=True).returncode != 0:
        pytest.skip("mount --bind was refused here (no CAP_SYS_ADMIN?)")
    try:
        if subprocess.run(["mount", "-o", "remount,ro,bind", str(folder)], capture_output=True).returncode != 0:
            pytest.skip("a read-only remount was refused here")
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=True)


@contextlib.contextmanager
def small_tmpfs(folder: Path, size: str = "4m"):
    """A small tmpfs mounted on folder (a disk to fill for real); skips where it cannot be mounted."""
    folder.mkdir(parents=True, exist_ok=True)
    if (
        os.geteuid() != 0
        or shutil.which("mount") is None
        or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)], capture_output=True
        ).returncode
    ):
        pytest.skip("mounting a small tmpfs needs root and mount(8); the file-size limit tests cover a full disk")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=True)


def fill(folder: Path, leave: int = 0) -> None:
    """Fill folder's file system, leaving about `leave` bytes free (whole pages)."""
    free = shutil.disk_usage(folder).free
    with open(folder / "filler", "wb") as f:
        f.write(b"\0" * max(free - leave, 0))


def small_files_only(limit: int):
    """preexec_fn: a file-size limit (ulimit -f) of `limit` bytes, its writes failing with EFBIG instead of a kill."""

    def preexec():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return preexec


def leftovers(folder: Path, keep: tuple[str, ...] = ()) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name not in keep and p.name != "filler")


def one_error(stderr: str, expected: str) -> None:
    lines = [line for line in stderr.strip().splitlines() if line]
    assert lines == [f"error: {expected}"], stderr


@pytest.fixture()
def analysed(tmp_path, example_run):
    """analysed(folder) -> a copy of the step example in folder, with its analysis (as `report` needs)."""

    def make(folder: Path) -> Path:
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / "step.h5"
        shutil.copyfile(example_run("step"), path)
        assert main(["analyze", str(path)]) == 0
        return path

    return make


def _report_error(out: Path) -> str:
    return f"{out}: cannot write the report ({{}}); nothing was written"


def test_a_report_into_a_read_only_folder_is_one_line_and_leaves_nothing(analysed, tmp_path, capsys):
    with shared_folder() as shared:
        folder = shared / "ro"
        run = analysed(folder)
        for p in folder.iterdir():
            p.chmod(0o644)
        (folder / "report.html").write_text("an older report\n")
        (folder / "report.html").chmod(0o644)
        folder.chmod(0o555)
        capsys.readouterr()
        warm = ["report", str(run), "-o", str(tmp_path / "warm.html")]
        for out in (folder / "report.html", folder / "new.html"):  # over an older one, and a new name
            proc = run_unprivileged(["report", str(run), "-o", str(out)], warm)
            assert proc.returncode == 2, proc.stderr
            one_error(proc.stderr, _report_error(out).format("Permission denied"))
            assert proc.stdout == ""
        assert leftovers(folder) == ["report.html", "step.analysis.json", "step.h5"]
        assert (folder / "report.html").read_text() == "an older report\n"


def test_a_report_on_a_read_only_file_system_is_one_line(analysed, tmp_path, monkeypatch):
    folder = tmp_path / "runs"
    run = analysed(folder)
    with read_only(folder):
        for args, out in (
            (["report", str(run), "-o", str(folder / "r.html")], folder / "r.html"),
            (["report"], Path("runs") / "report.html"),  # the default: runs/report.html
        ):
            proc = subprocess.run([*CLI, *args], capture_output=True, text=True, env=cli_env(), cwd=tmp_path)
            assert proc.returncode == 2 and proc.stdout == "", proc.stderr
            one_error(proc.stderr, _report_error(out).format("Read-only file system"))
        assert leftovers(folder) == ["step.analysis.json", "step.h5"]


@pytest.mark.parametrize("limit", [0, 4096, 40_000])  # the report is about 90 kB
def test_a_report_past_a_file_size_limit_is_one_line_and_leaves_no_partial_file(analysed, tmp_path, limit):
    folder = tmp_path / "runs"
    run = analysed(folder)
    out = folder / "r.html"
    proc = subprocess.run(
        [*CLI, "report", str(run), "-o", str(out)],
        capture_output=True,
        text=True,
        env=cli_env(),
        preexec_fn=small_files_only(limit),
    )
    assert proc.returncode == 2, proc.stderr
    one_error(proc.stderr, _report_error(out).format("File too large"))
    assert leftovers(folder) == ["step.analysis.json", "step.h5"]


def test_a_report_on_a_full_disk_says_no_space_left(analysed, tmp_path, example_run):
    with small_tmpfs(tmp_path / "small") as folder:
        run = analysed(folder)
        fill(folder, leave=4096)  # a page: less than the report needs
        out = folder / "r.html"
        proc = subprocess.run([*CLI, "report", str(run), "-o", str(out)], capture_output=True, text=True, env=cli_env())
        assert proc.returncode == 2, proc.stderr
        one_error(proc.stderr, _report_error(out).format("No space left on device"))
        assert leftovers(folder) == ["step.analysis.json", "step.h5"]
