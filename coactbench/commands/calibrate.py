"""`coactbench calibrate`: run a calibration campaign (or resume one) and write its certificate.

Thin: load the campaign and the rig, refuse overdue instruments, run the planned runs with the
operator's instructions, then evaluate and print each result with U and its decision.
"""

from __future__ import annotations

import sys
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from ..backends import DeviceName
from ..errors import InputError, Interrupted, LimitFailed
from ._render import OUTCOME_STYLE, wait_for_enter

console = Console(highlight=False)
err = Console(stderr=True, highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    app.command("calibrate")(calibrate)


def calibrate(
    campaign_file: Path | None = typer.Argument(None, metavar="CAMPAIGN.yaml", help="The campaign to run."),
    rig_file: Path | None = typer.Option(
        None, "--rig", metavar="RIG.yaml", help="Rig file (default: the built-in paper rig)."
    ),
    device: DeviceName = typer.Option(
        "sim", "--device", metavar="{sim,serial}", help="sim (the simulated rig) or serial (the real rig)."
    ),
    out_dir: Path = typer.Option(
        Path("runs"), "--out", metavar="DIR", help="Folder under which the campaign's folder is made."
    ),
    operator: str = typer.Option(
        "", "--operator", metavar="NAME", help="Who calibrates (recorded on the certificate)."
    ),
    resume: Path | None = typer.Option(
        None, "--resume", metavar="FOLDER", help="Resume the campaign that wrote FOLDER."
    ),
    allow_overdue: bool = typer.Option(
        False, "--allow-overdue", help="Run although an instrument is past its calibration due date (recorded)."
    ),
    quiet: bool = typer.Option(
        False, "--quiet", "-q", help="No operator instructions and no Enter to start on the real rig."
    ),
) -> None:
    """Run CAMPAIGN.yaml into runs/<UTC>_<name>/: the runs, calibration.json, certificate.html, rig.calibrated.yaml."""
    from ..calibration.campaign import load_campaign
    from ..calibration.evaluate import completed_campaign, finish_campaign
    from ..calibration.run import campaign_folder, load_state, run_planned, start_campaign
    from ..rig import load_rig

    if resume is not None:
        if campaign_file is not None:
            raise InputError("give CAMPAIGN.yaml or --resume FOLDER, not both")
        state = load_state(resume)
        complete = completed_campaign(state)
        if complete is not None:
            # nothing to resume: say so, show what it concluded, and run or write nothing
            err.print(
                f"campaign {state.campaign.model.name}: already complete in {state.folder} "
                f"(ended {complete.document.get('ended_utc') or 'at an unrecorded time'}); "
                f"nothing was run or rewritten",
                markup=False,
            )
            _print_outcome(complete)
            return
    else:
        if campaign_file is None:
            raise InputError("CAMPAIGN.yaml: missing; give a campaign file (e.g. calibrations/paper-usm.yaml)")
        rig = load_rig(rig_file)
        campaign = load_campaign(campaign_file, rig.config)
        _check_instruments(rig.config, allow_overdue)
        state = start_campaign(
            campaign,
            rig,
            device,
            campaign_folder(out_dir, campaign.model.name),
            operator=operator,
            allow_overdue=allow_overdue,
        )
    from ..rig import overdue_instruments

    overdue = overdue_instruments(state.rig.config)
    err.print(f"campaign {state.campaign.model.name}: {len(state.planned)} runs in {state.folder}", markup=False)
    try:
        run_planned(
            state,
            before=lambda planned, loaded: _before(state, planned, loaded, quiet),
            after=lambda planned, result: err.print(f"  {planned.file}: {result.status}", markup=False),
        )
    except Interrupted as exc:
        raise Interrupted(f"{exc}; resume with `coactbench calibrate --resume {state.folder}`") from None
    done = finish_campaign(state, overdue=overdue if state.allow_overdue else [])
    from ..catalog import index_if_present

    for warning in index_if_present([state.folder]):
        err.print(f"warning: {warning}", markup=False)
    _print_outcome(done)


def _print_outcome(done) -> None:
    """The judged results, the files the campaign wrote, and exit 3 when a result failed its limit."""
    _print_results(done.document)
    for path in (done.calibration_path, done.certificate_path, done.rig_path):
        if path is not None:
            console.print(str(path), markup=False)
    if done.failed:
        raise LimitFailed(f"a result failed its limit; see {done.certificate_path}")


def _check_instruments(cfg, allow_overdue: bool) -> None:
    from ..rig import overdue_instruments

    overdue = overdue_instruments(cfg)
    if overdue and not allow_overdue:
        raise InputError(
            f"instruments past their calibration due date: {', '.join(overdue)}; calibrate them "
            f"first, or run with --allow-overdue (it is recorded on the certificate)"
        )
    for what in overdue:
        err.print(f"warning: {what} is past its calibration due date (allowed, and recorded)", markup=False)


def _before(state, planned, loaded, quiet: bool) -> None:
    """On the real rig, tell the operator what the next protocol needs and wait for them."""
    if state.device != "serial" or quiet or planned.repeat > 0:
        return
    instructions = loaded.model.operator.instructions
    if instructions:
        err.print(f"operator: {instructions}", markup=False)
    if sys.stdin.isatty() and not wait_for_enter(
        err, f"{planned.file}: press Enter to start (Ctrl-C stops; resume later) "
    ):
        raise Interrupted(f"stopped before {planned.file}")


def _print_results(doc: dict) -> None:
    """The results judged against a limit; the others (with their budgets) are in the certificate."""
    from ..formatting import fmt_number

    judged = [r for r in doc["results"] if r.get("decision") in ("pass", "fail")]
    table = Table(title=f"calibration {doc['campaign']['name']}: {doc['decision'].upper()}", title_justify="left")
    for col in ("protocol", "result", "mean ± U", "unit", "k", "decision"):
        table.add_column(col, justify="right" if col in ("mean ± U", "k") else "left")
    for r in judged:
        decision = r["decision"]
        table.add_row(
            r["protocol"],
            r["name"],
            f"{fmt_number(r['mean'], 5, unicode=False)} ± {fmt_number(r['U'], 2, unicode=False)}",
            r["unit"],
            f"{r['k']:.2f}",
            f"[{OUTCOME_STYLE[decision]}]{decision.upper()}[/] ({r['rule']})",
        )
    console.print(table)
    rest = len(doc["results"]) - len(judged)
    if rest:
        console.print(f"{rest} more result(s) with their uncertainty budgets in the certificate", markup=False)
