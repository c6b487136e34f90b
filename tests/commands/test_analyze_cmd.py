"""`coactbench analyze`'s table as a user reads it in an 80-column terminal."""

from __future__ import annotations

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


def _table_lines(out: str) -> list[str]:
    return [line for line in out.splitlines() if line.startswith(("┃", "│"))]


def test_intervals_centred_on_the_value_read_as_plus_minus(example_run, capsys):
    path = example_run("mls")
    assert main(["analyze", str(path)]) == 0
    out = capsys.readouterr().out
    doc = json.loads(analysis_path(path).read_text())
    lo, hi = doc["results"]["dc_gain"]["ci95"]
    row = next(line for line in _table_lines(out) if "│ dc_gain " in line)
    assert f"± {(hi - lo) / 2:.2g}" in row
    # one line a result: nothing wraps at 80 columns
    assert all(len(line) <= 80 for line in out.splitlines() if line.startswith(("┃", "│", "┏", "└")))
    assert len([line for line in _table_lines(out) if line.startswith("│")]) == sum(
        not isinstance(r["value"], (list, dict)) for r in doc["results"].values()
    )


def test_columns_no_result_fills_are_left_out(example_run, capsys):
    assert main(["analyze", str(example_run("wall"))]) == 0
    header = _table_lines(capsys.readouterr().out)[0]
    assert "95 % CI" not in header  # the wall's results carry no intervals
    assert "limit" in header and "verdict" in header  # wall.yaml sets a limit


def test_a_folder_named_alone_is_analysed_as_runs_is(example_run, tmp_path, capsys, monkeypatch):
    folder = tmp_path / "lab"
    folder.mkdir()
    for kind in ("step", "wall"):
        shutil.copy(example_run(kind), folder / example_run(kind).name)
    monkeypatch.chdir(tmp_path)  # no runs/ here: the folder named is the one read
    assert main(["analyze", "lab", "--jobs", "1"]) == 0
    assert sorted(p.name for p in folder.glob("*.analysis.json")) == sorted(
        analysis_path(p).name for p in folder.glob("*.h5")
    )
    capsys.readouterr()
    assert main(["analyze", str(folder)]) == 0
    said = " ".join(capsys.readouterr().out.split())  # a long path wraps at the terminal's width
    assert said == f"nothing to analyse: every run in {folder}/ has a current analysis"


def test_a_folder_among_run_files_or_given_as_one_is_one_line(example_run, tmp_path, capsys):
    run = example_run("step")
    assert main(["analyze", str(tmp_path), str(run)]) == 2
    assert capsys.readouterr().err.strip() == (
        f"error: {tmp_path}: a folder among the names; give run files, or one folder alone"
    )
    assert (
        main(["show", str(run)]) == 0
        and main(["export", str(tmp_path), "--format", "csv", "-o", str(tmp_path / "x.csv")]) == 2
    )
    assert capsys.readouterr().err.strip() == f"error: {tmp_path}: a folder, not a run file (its runs: {tmp_path}/*.h5)"
    assert not list(tmp_path.iterdir())


# ---- a folder it cannot write to, a full disk (issue 12, class 4) -------------------------------------------------
# one `error:` line naming the analysis file and the system's reason, exit 2, and no analysis file (nor a
# temporary one) left behind; an analysis already there keeps its bytes

ANALYZE = [sys.executable, "-m", "coactbench.cli", "analyze"]
# analyses one run while privileged, so that every module it needs is loaded, then drops to an unprivileged
# user (the interpreter lives where that user may not read) and analyses the others
AS_USER = """
import os, sys
from coactbench.cli import main
warm, uid, gid, *args = sys.argv[1:]
main(["analyze", warm, "--json"])
os.setgroups([])
os.setgid(int(gid))
os.setuid(int(uid))
assert os.geteuid() == int(uid)
print("--- unprivileged ---", file=sys.stderr, flush=True)
sys.exit(main(["analyze", *args]))
"""


def _env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != "COACTBENCH_DB"}  # no catalog hook


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith((".analysis.json", ".tmp")))


def _one_error_line(stderr: str, target: Path, reason: str) -> None:
    lines = [line for line in stderr.strip().splitlines() if line]
    assert len(lines) == 1, stderr
    assert lines[0] == f"error: {target}: cannot write the analysis ({reason}); nothing was written for " + str(
        target.with_name(target.name.removesuffix(".analysis.json") + ".h5")
    )


@pytest.fixture
def runs_copy(example_run):
    """copy(folder, *kinds) -> the example runs of those kinds copied into folder (as runs/-style names)."""

    def copy(folder: Path, *names: str) -> list[Path]:
        folder.mkdir(parents=True, exist_ok=True)
        return [Path(shutil.copy(example_run(name), folder / f"{i:02d}-{name}.h5")) for i, name in enumerate(names)]

    return copy


@pytest.fixture
def shared_tmp():
    """A folder an unprivileged user can reach (pytest's own tmp folders are private to root)."""
    folder = Path(tempfile.mkdtemp(prefix="coactbench-ro-"))
    folder.chmod(0o755)
    yield folder
    for p in folder.rglob("*"):
        if p.is_dir():
            p.chmod(0o755)
    shutil.rmtree(folder)


def test_a_read_only_folder_gives_one_line_and_leaves_nothing(runs_copy, shared_tmp, tmp_path):
    """A chmod'ed folder, analysed by a user it does not let write (root ignores permissions: the check then
    runs as `nobody`, dropped to in a subprocess)."""
    folder = shared_tmp / "ro"
    paths = runs_copy(folder, "mls", "wall")
    for p in paths:
        p.chmod(0o644)
    analysis_path(paths[1]).write_text("an older analysis\n")
    analysis_path(paths[1]).chmod(0o644)
    folder.chmod(0o555)
    old = analysis_path(paths[1]).read_bytes()
    if os.geteuid() != 0:
        proc = subprocess.run([*ANALYZE, *map(str, paths)], capture_output=True, text=True, env=_env())
        stderr = proc.stderr
    else:
        try:
            user = pwd.getpwnam("nobody")
        except KeyError:
            pytest.skip("running as root and there is no `nobody` user to drop to: a chmod'ed folder checks nothing")
        (warm,) = runs_copy(tmp_path / "warm", "mls")
        args = [str(warm), str(user.pw_uid), str(user.pw_gid), *map(str, paths)]
        proc = subprocess.run([sys.executable, "-c", AS_USER, *args], capture_output=True, text=True, env=_env())
        assert "--- unprivileged ---" in proc.stderr, proc.stderr
        stderr = proc.stderr.split("--- unprivileged ---", 1)[1]
    assert proc.returncode == 2, stderr
    _one_error_line(stderr, analysis_path(paths[0]), "Permission denied")
    assert "internal error" not in stderr and "Traceback" not in stderr
    assert _leftovers(folder) == [analysis_path(paths[1]).name]  # the older analysis, and nothing new
    assert analysis_path(paths[1]).read_bytes() == old


def _read_only_mount(folder: Path):
    """Bind-mount folder read-only over itself (root's writes fail too: EROFS); None when this cannot be done."""
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return None
    if subprocess.run(["mount", "--bind", str(folder), str(folder)], capture_output=True).returncode != 0:
        return None
    if subprocess.run(["mount", "-o", "remount,ro,bind", str(folder)], capture_output=True).returncode != 0:
        subprocess.run(["umount", str(folder)], capture_output=True)
        return None
    return folder


def test_a_read_only_file_system_gives_one_line_and_leaves_nothing(runs_copy, tmp_path, monkeypatch):
    folder = tmp_path / "runs"
    paths = runs_copy(folder, "mls", "step")
    if _read_only_mount(folder) is None:
        pytest.skip("a read-only bind mount needs root and mount(8); the chmod'ed folder test covers the rest")
    try:
        # named files, then runs/ with no names (every run pending): both stop at the first write
        proc = subprocess.run([*ANALYZE, *map(str, paths)], capture_output=True, text=True, env=_env())
        assert proc.returncode == 2
        _one_error_line(proc.stderr, analysis_path(paths[0]), "Read-only file system")
        proc = subprocess.run([*ANALYZE, "--json"], capture_output=True, text=True, env=_env(), cwd=tmp_path)
        assert proc.returncode == 2 and proc.stdout == ""
        _one_error_line(proc.stderr, analysis_path(Path("runs") / paths[0].name), "Read-only file system")
        assert _leftovers(folder) == []
    finally:
        subprocess.run(["umount", str(folder)], check=True)


def _small_files_only(limit: int):
    def preexec():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails (EFBIG) instead of killing
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return preexec


def test_a_full_disk_gives_one_line_and_leaves_no_partial_analysis(runs_copy, tmp_path):
    """The file-size limit (ulimit -f) stops the analysis part-way through its write, as a full disk does."""
    folder = tmp_path / "runs"
    paths = runs_copy(folder, "mls", "wall")
    analysis_path(paths[0]).write_text("an older analysis\n")
    old = analysis_path(paths[0]).read_bytes()
    proc = subprocess.run(
        [*ANALYZE, *map(str, paths)], capture_output=True, text=True, env=_env(), preexec_fn=_small_files_only(4096)
    )
    assert proc.returncode == 2, proc.stderr
    _one_error_line(proc.stderr, analysis_path(paths[0]), "File too large")
    assert _leftovers(folder) == [analysis_path(paths[0]).name] and analysis_path(paths[0]).read_bytes() == old
    # with the room back, the same command writes both analyses whole
    proc = subprocess.run([*ANALYZE, *map(str, paths)], capture_output=True, text=True, env=_env())
    assert proc.returncode == 0, proc.stderr
    for p in paths:
        assert json.loads(analysis_path(p).read_text())["format"] == "coactbench.analysis"
    assert not [p for p in folder.iterdir() if p.name.endswith(".tmp")]


def test_a_disk_that_fills_gives_no_space_left(runs_copy, tmp_path):
    """A real full file system: a small tmpfs with only a few kB free (root only)."""
    folder = tmp_path / "small"
    folder.mkdir()
    if (
        os.geteuid() != 0
        or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(folder)], capture_output=True
        ).returncode
    ):
        pytest.skip("mounting a small tmpfs needs root and mount(8); the file-size limit test covers a full disk")
    try:
        (path,) = runs_copy(folder, "mls")
        free = shutil.disk_usage(folder).free
        with open(folder / "filler", "wb") as f:
            f.write(b"\0" * max(free - 4096, 0))  # a page left: less than the analysis needs
        proc = subprocess.run([*ANALYZE, str(path)], capture_output=True, text=True, env=_env())
        assert proc.returncode == 2, proc.stderr
        _one_error_line(proc.stderr, analysis_path(path), "No space left on device")
        assert _leftovers(folder) == []
    finally:
        subprocess.run(["umount", str(folder)], check=True)
