"""The report of the five example runs as a reader meets it: in a real browser (headless Chromium)."""

from __future__ import annotations

import pytest

from ._chromium import find_chromium, inspect_page

pytestmark = [
    pytest.mark.skipif(
        find_chromium() is None,
        reason="Chromium is not installed (apt-get install chromium; .ci/run installs it): the browser checks cannot run",
    ),
    # on one xdist worker: the report its fixtures build is made once, not once per worker (decision 0018)
    pytest.mark.xdist_group("report_browser"),
]

# figures per kind the report must draw (Fig. 3-9; the mls run adds its residual tests, decision 0011)
FIGURES = {"run1": 2, "run2": 4, "run3": 2, "run4": 2, "run5": 2}

# What a reader at this width sees: the page's scroll width, and per figure the smallest text as
# rendered, its font size (getComputedStyle) times the SVG's scale on the screen (getScreenCTM, so a
# rotated label counts at its own size), for every <text> that has a box (getBoundingClientRect)
LAYOUT = """
(() => {
  const figures = Array.from(document.querySelectorAll('figure.plot')).map(f => {
    const sizes = Array.from(f.querySelectorAll('svg text')).filter(t => {
      const r = t.getBoundingClientRect(); return r.width > 0 && r.height > 0;
    }).map(t => {
      const m = t.getScreenCTM();
      return parseFloat(getComputedStyle(t).fontSize) * Math.hypot(m.a, m.b);
    });
    const box = f.getBoundingClientRect();
    return {id: f.id, texts: sizes.length, smallest: Math.min(...sizes), right: box.right};
  });
  const verdicts = Array.from(document.querySelectorAll('table.summary .outcome, table.overview .outcome'))
    .map(e => e.getBoundingClientRect().right);
  return {
    scroll_width: document.scrollingElement.scrollWidth,
    viewport: window.innerWidth,
    body_right: document.body.getBoundingClientRect().right,
    figures: figures,
    verdict_right: Math.max(...verdicts),
    verdicts: verdicts.length,
  };
})()
"""


def _layout(page, width: int) -> dict:
    seen = inspect_page(page, width=width, evaluate=LAYOUT)
    assert seen["exceptions"] == []
    assert [c for c in seen["console"] if c["level"] in ("error", "warning", "assert")] == []
    assert [e for e in seen["log"] if e["level"] in ("error", "warning")] == []
    assert seen["requests"] == []
    return seen["value"]


@pytest.fixture(scope="module")
def layout_at(five_run_report):
    """layout_at(width) -> _layout of the five-run report at that width, measured once (a Chromium each) for the
    module's tests, which only read it."""
    measured: dict[int, dict] = {}

    def get(width: int) -> dict:
        if width not in measured:
            measured[width] = _layout(five_run_report["path"], width)
        return measured[width]

    return get


@pytest.mark.parametrize("width", [1280, 400, 360])
def test_the_page_never_scrolls_sideways_and_the_verdicts_are_on_screen(layout_at, width):
    layout = layout_at(width)
    assert layout["viewport"] == width
    assert layout["scroll_width"] <= width, layout["scroll_width"]
    # the summary reflows on a phone: every verdict is on screen, none is scrolled off to the right
    assert layout["verdicts"] > 5 and layout["verdict_right"] <= width, layout["verdict_right"]
    for f in layout["figures"]:
        assert f["right"] <= width, f  # a figure wider than the screen scrolls inside its own box
    print(f"\n{width} px: scrollWidth {layout['scroll_width']}")


def test_every_figures_smallest_text_is_at_least_9_px_at_1280_and_legible_at_400(layout_at):
    wide, narrow = layout_at(1280), layout_at(400)
    assert len(wide["figures"]) == sum(FIGURES.values()) == len(narrow["figures"])
    for f in wide["figures"]:
        assert f["texts"] > 5 and f["smallest"] >= 9.0, f
        assert f["smallest"] <= 14.0, f  # and not blown up on a wide screen
    for f in narrow["figures"]:
        assert f["smallest"] >= 8.5, f  # a figure is never squeezed below 480 px: it scrolls in its box instead
    print(
        "\nsmallest figure text: 1280 px "
        + ", ".join(f"{f['id']} {f['smallest']:.2f}" for f in wide["figures"])
        + "; 400 px "
        + ", ".join(f"{f['id']} {f['smallest']:.2f}" for f in narrow["figures"])
    )


def test_the_harness_sees_console_errors_and_requests(tmp_path):
    """A check of the check: a page with an error, a failing script and a network request is caught."""
    page = tmp_path / "bad.html"
    page.write_text(
        "<!DOCTYPE html><html><body><figure class='plot' id='f'><svg width='10' height='0'></svg></figure>"
        "<img src='http://127.0.0.1:9/x.png'><script>console.error('boom'); undefined_fn();</script>"
        "</body></html>",
        encoding="utf-8",
    )
    seen = inspect_page(page)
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
        assert f["width"] <= 756.5, f  # at most 1.5x the figure's 504 pt: text no larger than 13.5 px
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
        evaluate="""
        Array.from(document.querySelectorAll('.status-bad')).map(e => [e.textContent, getComputedStyle(e).color])""",
    )
    shown = seen["value"]
    assert ["aborted", "rgb(179, 38, 30)"] in shown
    assert any(text.startswith("limit: force") and colour == "rgb(179, 38, 30)" for text, colour in shown)
    assert seen["exceptions"] == [] and seen["requests"] == []
