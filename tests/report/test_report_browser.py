"""The report of the five example runs as a reader meets it: in a real browser (headless Chromium)."""

from __future__ import annotations

import pytest

from ._chromium import find_chromium, inspect_page

pytestmark = pytest.mark.skipif(
    find_chromium() is None,
    reason="Chromium is not installed (apt-get install chromium; .ci/run installs it): the browser checks cannot run",
)

# figures per kind the report must draw (Fig. 3-9; the mls run adds its residual tests, decision 0011)
FIGURES = {"run1": 2, "run2": 4, "run3": 2, "run4": 2, "run5": 2}


def test_the_harness_sees_console_errors_and_requests(tmp_path):
    """A check of the check: a page with an error, a failing script and a network request is caught."""
    page = tmp_path / "bad.html"
    page.write_text(
        "<!DOCTYPE html><html><body><figure class='plot' id='f'><svg width='10' height='0'></svg></figure>"
        "<img src='http://127.0.0.1:9/x.png'><script>console.error('boom'); undefined_fn();</script>"
        "</body></html>",
        encoding="utf-8",
    )
    seen = inspect_page(page, tmp_path / "bad.png")
    assert any(c["level"] == "error" and "boom" in c["text"] for c in seen["console"])
    assert seen["exceptions"]
    assert any("127.0.0.1:9" in r for r in seen["requests"])
    assert seen["figures"] == [{"id": "f", "has_svg": True, "width": 10, "height": 0}]


def test_five_run_report_renders_every_figure_without_errors(five_run_report, tmp_path):
    shot = tmp_path / "report.png"
    seen = inspect_page(five_run_report["path"], shot)
    figures = seen["figures"]
    per_run = {}
    for f in figures:
        per_run[f["id"].split("-")[0]] = per_run.get(f["id"].split("-")[0], 0) + 1
    assert per_run == FIGURES, figures
    for f in figures:
        assert f["has_svg"] and f["width"] > 300 and f["height"] > 100, f
    assert seen["exceptions"] == []
    assert [c for c in seen["console"] if c["level"] in ("error", "warning", "assert")] == []
    assert [e for e in seen["log"] if e["level"] in ("error", "warning")] == []
    assert seen["requests"] == [], "the page must load nothing but itself"
    assert shot.stat().st_size > 50_000 and shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    print(f"\nscreenshot {shot} ({seen['page_height']} px tall); page loaded in {seen['load_s']:.2f} s")


def test_an_aborted_run_shows_its_status_in_red(hostile_aborted_run, tmp_path):
    from coactbench.cli import main

    page = tmp_path / "aborted.html"
    assert main(["report", str(hostile_aborted_run), "-o", str(page)]) in (0, 3)
    seen = inspect_page(
        page,
        tmp_path / "aborted.png",
        evaluate="""
        Array.from(document.querySelectorAll('.status-bad')).map(e => [e.textContent, getComputedStyle(e).color])""",
    )
    shown = seen["value"]
    assert ["aborted", "rgb(179, 38, 30)"] in shown
    assert any(text.startswith("limit: force") and colour == "rgb(179, 38, 30)" for text, colour in shown)
    assert seen["exceptions"] == [] and seen["requests"] == []
