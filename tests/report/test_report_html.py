"""The report's HTML: self-contained, escaped, reproducible, complete (summary, paper values, provenance)."""

from __future__ import annotations

import html
import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

from coactbench.cli import main
from coactbench.kinds import paper_values
from coactbench.report import load_report_run, render_report
from coactbench.storage import Event, read_run

from .conftest import HOSTILE_DESCRIPTION, HOSTILE_OPERATOR, ORDER

CREATED = re.compile(r"<time>[^<]*</time>")


def _sections(page: str) -> list[str]:
    return re.findall(r'<section class="run" id="run\d+">.*?</section>', page, flags=re.S)


def test_five_run_report_is_one_small_self_contained_file(five_run_report):
    page = five_run_report["html"]
    size = five_run_report["path"].stat().st_size
    print(f"\nfive-run report: {size} bytes, written in {five_run_report['seconds']:.2f} s")
    assert size < 3_000_000
    assert page.count("<svg") == 12 and page.count("</svg>") == 12
    # nothing to fetch: no script, no stylesheet or image links, no remote URL outside the SVG namespaces
    assert "<script" not in page and "<link" not in page and "@import" not in page and "<img" not in page
    assert not re.search(r'\b(src|href)="(?!#)', page.replace('xmlns:xlink="http://www.w3.org/1999/xlink"', ""))
    assert "default-src 'none'" in page
    urls = set(re.findall(r"https?://[^\s\"'<>)]+", page))
    assert urls <= {
        "http://www.w3.org/2000/svg",
        "http://www.w3.org/1999/xlink",
        "http://purl.org/dc/elements/1.1/",
        "http://creativecommons.org/ns#",
        "http://www.w3.org/1999/02/22-rdf-syntax-ns#",
        "https://matplotlib.org/",
        "http://purl.org/dc/dcmitype/StillImage",
    }, urls
    # ids are unique across the inlined SVGs
    ids = re.findall(r'\bid="([^"]+)"', page)
    assert len(ids) == len(set(ids))


def test_summary_lists_every_result_with_limit_verdict_and_paper_value(five_run_report, analyzed_runs):
    page = five_run_report["html"]
    summary = page[page.index('<table class="summary">') :]
    summary = summary[: summary.index("</table>")]
    for name in ORDER:
        doc = load_report_run(analyzed_runs[name]).analysis
        for result in doc["results"]:
            assert f'<td class="name">{result}</td>' in summary, (name, result)
        for result, verdict in doc["verdicts"].items():
            row = summary[summary.index(f'<td class="name">{result}</td>') :]
            row = row[: row.index("</tr>")]
            assert verdict["outcome"].upper() in row
    # the paper's values sit beside ours, with where the paper gives them
    for (kind, result), paper in paper_values().items():
        doc_kinds = {load_report_run(p).analysis["kind"] for p in analyzed_runs.values()}
        if kind not in doc_kinds:
            continue
        results = {r for p in analyzed_runs.values() for r in load_report_run(p).analysis["results"]}
        if result in results:
            assert html.escape(paper.text, quote=False) in summary and html.escape(paper.where, quote=False) in summary
    assert "61.5 N/mm" in summary and "65.1 N/mm" in summary  # Eq. 11 and its correction
    assert "81.94 %" in summary and "0.9587" in summary and "0.0464" in summary and "0.0416" in summary
    if five_run_report["code"] == 3:
        assert "FAIL" in summary
    assert five_run_report["code"] == (3 if "outcome fail" in summary else 0)


def test_every_run_has_provenance(five_run_report, analyzed_runs):
    page = five_run_report["html"]
    sections = _sections(page)
    assert len(sections) == 5
    for name, section in zip(ORDER, sections):
        run = read_run(analyzed_runs[name])
        a = run.attrs
        for text in (
            a["run_id"],
            a["protocol_sha256"],
            a["samples_sha256"],
            a["rig_id"],
            a["software_version"],
            "SIM-0001",
            "SIM-0002",
            "coact-usm-sim",
            "SRI M3701 (sim)",
            "tick lateness",
            "p50",
            "p99",
            "max",
            f'<dt>seed</dt><dd class="">{a["seed"]}</dd>',
            "complete",
        ):
            assert text in section, (name, text)
    step = sections[0]
    assert "Per-step results" in step and step.count("<tr>") > 10


class _Page(HTMLParser):
    """The tags and the text a browser would see."""

    def __init__(self, page: str):
        super().__init__(convert_charrefs=True)
        self.tags: list[str] = []
        self.text: list[str] = []
        self.feed(page)

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)

    def handle_data(self, data):
        self.text.append(data)


def test_user_text_is_escaped(hostile_aborted_run, tmp_path):
    out = tmp_path / "hostile.html"
    from coactbench.cli import main

    assert main(["report", str(hostile_aborted_run), "-o", str(out)]) in (0, 3)
    page = out.read_text(encoding="utf-8")
    parsed = _Page(page)
    assert "script" not in parsed.tags and "b" not in parsed.tags
    # the operator and the description are there, character for character, as text
    assert HOSTILE_OPERATOR in parsed.text and HOSTILE_DESCRIPTION in parsed.text
    assert "<script" not in page and "<b>bold</b>" not in page


def test_event_messages_and_reasons_are_escaped_too(hostile_aborted_run):
    item = load_report_run(hostile_aborted_run)
    item.run.events.append(Event(1.0, "<i>level</i>", "<img src=x onerror=alert(1)>"))
    item.run.attrs["status_reason"] = "<svg onload=alert(2)>"
    page = render_report([item], created_utc="T")
    parsed = _Page(page)
    assert "img" not in parsed.tags and "i" not in parsed.tags
    assert "<img src=x onerror=alert(1)>" in parsed.text and "<i>level</i>" in parsed.text
    assert any("<svg onload=alert(2)>" in t for t in parsed.text)
    assert "<svg onload" not in page


def test_aborted_run_is_shown_in_red_with_its_reason(hostile_aborted_run, tmp_path):
    page = render_report([load_report_run(hostile_aborted_run)], created_utc="T")
    reason = read_run(hostile_aborted_run).attrs["status_reason"]
    assert reason.startswith("limit: force")
    section = _sections(page)[0]
    assert re.search(
        r'<span class="status-bad">aborted</span>; reason: <span class="status-bad">' + re.escape(reason), section
    )
    overview = page[page.index('<table class="overview">') : page.index('<h2 id="summary">')]
    assert f'<span class="status-bad">aborted</span>: {reason}' in overview
    assert re.search(r"\.status-bad \{ color: var\(--fail\)", page) and "--fail: #b3261e" in page  # red
    assert "did not complete" in page


def test_an_interrupted_run_is_shown_as_such(analyzed_runs):
    item = load_report_run(analyzed_runs["step"])
    item.run.interrupted = True
    page = render_report([item], created_utc="T")
    assert '<span class="status-bad">interrupted</span>' in page and "did not complete" in page


def test_same_runs_give_the_same_html_apart_from_the_creation_time(analyzed_runs, five_run_report, tmp_path):
    # two separate processes (matplotlib's SVG ids would differ between processes without a fixed salt):
    # the session's report, made in this one by the same command on the same files, and one made in another
    out = tmp_path / "again.html"
    done = subprocess.run(
        [sys.executable, "-m", "coactbench.cli", "report", *(str(analyzed_runs[n]) for n in ORDER), "-o", str(out)],
        check=False,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode in (0, 3), done.stderr
    outs = [five_run_report["html"], out.read_text(encoding="utf-8")]
    assert len(CREATED.findall(outs[0])) == 1 and len(CREATED.findall(outs[1])) == 1
    a, b = (CREATED.sub("<time></time>", o) for o in outs)
    assert a == b


def test_figures_use_the_run_and_the_analysis(five_run_report):
    page = five_run_report["html"]
    sections = dict(zip(ORDER, _sections(page)))
    assert "recomputed here" in sections["mls"] and "cut-off" in sections["mls"]
    assert "estimation" in sections["mls"] and "validation" in sections["mls"]
    assert "median delay" in sections["step"] and "paper: delay 7 ms" in sections["step"]
    assert "sign(v)" in sections["free"]
    assert "Eq. 10" in sections["sweep"] and "max clearance" in sections["sweep"]
    assert "inside the wall" in sections["wall"] and "Eq. 11 bound" in sections["wall"]


def test_render_is_pure(analyzed_runs):
    items = [load_report_run(analyzed_runs[n]) for n in ("step", "wall")]
    assert render_report(items, created_utc="X") == render_report(items, created_utc="X")


def test_module_data_ships_the_template():
    import coactbench.report as report

    assert (Path(report.__file__).parent / "templates" / "report.html").exists()


def test_sections_drawn_on_two_processes_give_the_same_page(analyzed_runs, tmp_path):
    # `report --jobs 2`: the MLS section (the costly one) goes to the pool, the wall's is drawn here while the
    # pool's fork server starts; the page is the one process's
    runs = [str(analyzed_runs[n]) for n in ("mls", "wall")]
    pages = []
    for jobs in ("1", "2"):
        out = tmp_path / f"jobs-{jobs}.html"
        assert main(["report", *runs, "-o", str(out), "--jobs", jobs]) in (0, 3)
        pages.append(CREATED.sub("<time></time>", out.read_text("utf-8")))
    assert pages[0].count("<svg") == 6 and pages[1] == pages[0]


def test_a_report_of_fewer_runs_than_sections_pool_from_is_drawn_here_by_default(analyzed_runs, tmp_path, monkeypatch):
    """Without jobs, a report starts a pool only from pool.SECTIONS_POOL_FROM runs on (its start costs more than a few
    sections); with more runs it spreads them over a process per core."""
    from coactbench import pool
    from coactbench.report import build

    asked: list[int] = []

    def in_order_here(fn, items, *, jobs, **_):
        asked.append(jobs)
        return map(fn, items)  # the same sections, here: what is checked is the number of processes asked for

    monkeypatch.setattr(pool, "map_in_order", in_order_here)
    monkeypatch.setattr(pool, "default_jobs", lambda: 2)
    paths = [analyzed_runs[n] for n in ("step", "wall")]
    monkeypatch.setattr(pool, "SECTIONS_POOL_FROM", len(paths) + 1)
    build.write_report(paths, tmp_path / "few.html", jobs=None)
    assert asked == []
    monkeypatch.setattr(pool, "SECTIONS_POOL_FROM", len(paths))
    build.write_report(paths, tmp_path / "many.html", jobs=None)
    assert asked == [2]
    one, many = (CREATED.sub("", (tmp_path / f).read_text("utf-8")) for f in ("few.html", "many.html"))
    assert many == one


def test_a_ctrl_c_at_a_parallel_reports_start_is_one_line_and_writes_nothing(analyzed_runs, tmp_path):
    """A terminal's Ctrl-C reaches the command and the sections' fork server (importing matplotlib and scipy
    while the command imports its own): sent as the server appears, the command's one line, exit 130, no
    traceback from anyone, and no page."""
    from tests._process import interrupt_as_the_fork_server_appears

    out = tmp_path / "report.html"
    cmd = [sys.executable, "-m", "coactbench.cli", "report", *(str(analyzed_runs[n]) for n in ORDER)]
    code, err = interrupt_as_the_fork_server_appears([*cmd, "-o", str(out), "--jobs", "2"])
    assert code == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert err.strip() == "interrupted", err
    assert not out.exists() and list(tmp_path.iterdir()) == []
