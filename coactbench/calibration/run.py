"""Running a calibration campaign: its runs in order into one folder, resumable, then the evaluation.

The folder `runs/<UTC>_<campaign>/` holds `campaign.json` (the campaign, rig and protocol
texts it runs, and its planned runs with their seeds), the run files with their analyses,
and at the end `calibration.json`, `certificate.html` and `rig.calibrated.yaml`. A campaign
that stops (Ctrl-C, a device fault) resumes from its folder alone: finished runs (complete
and analysed) are kept, an unfinished run file is moved to `unfinished/` (nothing is lost)
and run again with the same seed, so the result is the same as an uninterrupted campaign's.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from .. import __version__
from ..analyze import analysis_document, analyze_run, read_analysis_file
from ..backends import open_devices
from ..errors import DeviceError, InputError
from ..protocol import LoadedProtocol, protocol_from_text
from ..rig import Rig, rig_from_text
from ..runner import run_protocol
from ..storage import analysis_path, os_error_reason, read_run, write_json_atomic
from ..storage.reader import read_attrs
from ..yamlio import load_model, parse_yaml_text
from . import STATE_FILE
from .campaign import Campaign, CampaignModel, PlannedRun

STATE_FORMAT = "coactbench.campaign"
UNFINISHED = "unfinished"

BeforeRun = Callable[[PlannedRun, LoadedProtocol], None]


@dataclass(frozen=True)
class CampaignState:
    """A campaign as its folder records it: what to run, on which rig, with which device."""

    folder: Path
    campaign: Campaign
    rig: Rig
    device: str
    operator: str
    allow_overdue: bool
    started_utc: str

    @property
    def planned(self) -> list[PlannedRun]:
        return self.campaign.planned_runs()


def campaign_folder(out_dir: Path, name: str, when: datetime | None = None) -> Path:
    when = when or datetime.now(UTC)
    return Path(out_dir) / f"{when.strftime('%Y%m%dT%H%M%SZ')}_{name}"


def start_campaign(
    campaign: Campaign, rig: Rig, device: str, folder: Path, *, operator: str, allow_overdue: bool
) -> CampaignState:
    """Create the folder and record what it will run; refuses an existing folder."""
    if folder.exists():
        raise InputError(f"{folder}: already exists; resume it with `coactbench calibrate --resume {folder}`")
    try:
        folder.mkdir(parents=True)
    except OSError as exc:
        raise InputError(f"{folder}: cannot create the campaign folder ({os_error_reason(exc)})") from None
    state = CampaignState(
        folder, campaign, rig, device, operator, allow_overdue, datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    )
    record = {
        "format": STATE_FORMAT,
        "format_version": 1,
        "software_version": __version__,
        "started_utc": state.started_utc,
        "device": device,
        "operator": operator,
        "allow_overdue": allow_overdue,
        "campaign": {"source": campaign.source, "text": campaign.text},
        "rig": {"source": rig.source, "text": rig.text},
        "protocols": [{"source": p.source, "text": p.text} for p in campaign.protocols],
        "runs": [vars(r) for r in campaign.planned_runs()],
    }
    try:
        write_json_atomic(folder / STATE_FILE, record)
    except OSError as exc:
        shutil.rmtree(folder, ignore_errors=True)  # an empty folder that records nothing is no campaign
        raise InputError(
            f"{folder / STATE_FILE}: cannot write the campaign record ({os_error_reason(exc)}); nothing was run"
        ) from None
    return state


def load_state(folder: Path) -> CampaignState:
    """The campaign recorded in a folder, rebuilt from the texts it ran (not from the files, which may have changed)."""
    path = Path(folder) / STATE_FILE
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(
            f"{path}: not a campaign folder's record ({exc.__class__.__name__}); "
            f"--resume takes the folder a campaign wrote"
        ) from None
    if not isinstance(doc, dict) or doc.get("format") != STATE_FORMAT:
        raise InputError(f"{path}: not a coactbench campaign record")
    rig = rig_from_text(doc["rig"]["text"], doc["rig"]["source"])
    text, source = doc["campaign"]["text"], doc["campaign"]["source"]
    model = load_model(CampaignModel, parse_yaml_text(text, source))
    assert isinstance(model, CampaignModel)
    protocols = tuple(protocol_from_text(p["text"], rig.config, p["source"]) for p in doc["protocols"])
    campaign = Campaign(model, source, text, protocols)
    return CampaignState(
        Path(folder),
        campaign,
        rig,
        doc["device"],
        doc.get("operator", ""),
        bool(doc.get("allow_overdue")),
        doc.get("started_utc", ""),
    )


def finished(folder: Path, planned: PlannedRun) -> bool:
    """Whether a planned run's file is complete and has a current analysis."""
    path = folder / planned.file
    if not path.exists():
        return False
    try:
        attrs = read_attrs(path)
        doc = read_analysis_file(path)
    except InputError:
        return False
    # a complete run records its samples' hash; its analysis is current when made from that hash
    return (
        attrs.get("status") == "complete" and doc is not None and doc.get("samples_sha256") == attrs["samples_sha256"]
    )


def set_aside(folder: Path, planned: PlannedRun) -> Path | None:
    """Move an unfinished run file (and its analysis) to unfinished/, under a name not yet taken."""
    path = folder / planned.file
    if not path.exists():
        return None
    target_dir = folder / UNFINISHED
    target_dir.mkdir(exist_ok=True)
    k = 1
    while (target := target_dir / f"{path.stem}.{k}{path.suffix}").exists():
        k += 1
    shutil.move(str(path), target)
    if analysis_path(path).exists():
        shutil.move(str(analysis_path(path)), analysis_path(target))
    return target


def run_planned(
    state: CampaignState, before: BeforeRun | None = None, after: Callable[[PlannedRun, Any], None] | None = None
) -> None:
    """Run every planned run not finished yet, in order, each analysed as soon as it ends.

    An interruption or a fault propagates (the run file keeps its samples and says why);
    calling again resumes.
    """
    for planned in state.planned:
        if finished(state.folder, planned):
            continue
        set_aside(state.folder, planned)
        loaded = state.campaign.protocols[planned.entry]
        if before is not None:
            before(planned, loaded)
        path = state.folder / planned.file
        devices = open_devices(state.device, state.rig, loaded.model, planned.seed)
        result = run_protocol(loaded, state.rig, devices, path, seed=planned.seed, operator=state.operator)
        run = read_run(path, with_truth=False)
        target = analysis_path(path)
        try:
            write_json_atomic(target, analysis_document(run, analyze_run(run)))  # all or nothing
        except OSError as exc:
            raise InputError(
                f"{target}: cannot write the analysis ({os_error_reason(exc)}); nothing was written for {path}; "
                f"make room and resume with `coactbench calibrate --resume {state.folder}`"
            ) from None
        if after is not None:
            after(planned, result)
        if result.status != "complete":
            raise DeviceError(
                f"{path}: the run ended {result.status} ({result.reason}); fix the cause and "
                f"resume with `coactbench calibrate --resume {state.folder}`"
            )
