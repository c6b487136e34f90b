"""`coactbench show`: what users typed is shown as they typed it, never read as Rich markup."""

from __future__ import annotations

import shutil

import h5py
import pytest

from coactbench.cli import main


@pytest.mark.parametrize("operator", ["[/]", "[bold]ana[/bold]", "[link=x]y", "a [red]b"])
def test_markup_in_an_operators_name_is_shown_as_text(example_run, tmp_path, capsys, operator):
    path = tmp_path / "step.h5"
    shutil.copyfile(example_run("step"), path)
    with h5py.File(path, "r+") as f:  # as `run --operator` records it
        f.attrs["operator"] = operator
    assert main(["show", str(path)]) == 0
    out = capsys.readouterr().out
    assert any(line.strip("│ ").startswith("operator") and operator in line for line in out.splitlines()), out


def test_a_folder_listing_with_markup_in_a_file_name(example_run, tmp_path, monkeypatch, capsys):
    runs = tmp_path / "runs"
    runs.mkdir()
    shutil.copyfile(example_run("step"), runs / "[bold]x.h5")
    monkeypatch.chdir(tmp_path)
    assert main(["show"]) == 0
    assert "[bold]x.h5" in capsys.readouterr().out


def test_a_folder_listing_says_what_is_wrong_with_a_damaged_file(example_run, tmp_path, monkeypatch, capsys):
    """A damaged file is listed as unreadable with the part that is wrong, and the others still listed."""
    runs = tmp_path / "runs"
    runs.mkdir()
    shutil.copyfile(example_run("step"), runs / "good.h5")
    for name, damage in (
        ("noproto.h5", lambda f: f.__delitem__("protocol")),
        ("nokind.h5", lambda f: f.attrs.__delitem__("kind")),
    ):
        shutil.copyfile(example_run("step"), runs / name)
        with h5py.File(runs / name, "r+") as f:
            damage(f)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("coactbench.commands.show.console.width", 200)
    assert main(["show"]) == 0
    out = capsys.readouterr().out
    assert "damaged run file: /protocol is missing" in out
    assert "damaged run file: the root attribute kind is missing" in out
    assert "good.h5" in out and "complete" in out
