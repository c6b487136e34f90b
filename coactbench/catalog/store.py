"""The catalog database: where it is, opening it (created or migrated), indexing files into it, and finding entries.

Indexing is idempotent and incremental: a file whose size and modification time are those
recorded is skipped without being read; one whose bytes hash to the recorded SHA-256 is
skipped too (only its stat is updated). It is tolerant: a file that cannot be read is recorded
in `problems` with its reason and the rest are indexed. Everything goes through SQLAlchemy
Core, so SQLite and PostgreSQL run the same statements.
"""

from __future__ import annotations

import json
import os
import socket
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection, Engine

from ..errors import InputError
from ..storage.files import analysis_path, file_identity, file_sha256, utc_now
from . import schema
from .hook import DEFAULT_PATH, ENV
from .records import CALIBRATION_FILE, Record, calibration_id_of, calibration_record, read_calibration, run_record


def catalog_url(db: str | None = None) -> str:
    """`--db`, else $COACTBENCH_DB, else runs/catalog.sqlite; a plain path is an SQLite file."""
    url = db or os.environ.get(ENV) or str(DEFAULT_PATH)
    return url if "://" in url else f"sqlite:///{url}"


def describe(url: str) -> str:
    """The URL without its password, for messages."""
    try:
        return sa.engine.make_url(url).render_as_string(hide_password=True)
    except sa.exc.ArgumentError:
        return url


def open_catalog(db: str | None = None, *, create: bool = True) -> Engine:
    """The catalog's engine, its schema created or migrated; a bad URL or an unreachable server is an InputError."""
    url = catalog_url(db)
    where = describe(url)
    try:
        parsed = sa.engine.make_url(url)
    except sa.exc.ArgumentError:
        raise InputError(
            f"--db {url!r}: not a database URL (e.g. postgresql+psycopg://host/db or a .sqlite file)"
        ) from None
    if parsed.get_backend_name() == "sqlite" and parsed.database:
        target = Path(parsed.database)
        if not create and not target.exists():
            raise InputError(f"{target}: no catalog there; make one with `coactbench catalog index`")
        if not target.parent.is_dir():
            raise InputError(f"{target}: no such folder {target.parent}")
    try:
        engine = sa.create_engine(url)
        schema.upgrade(engine, where)
    except sa.exc.NoSuchModuleError:
        raise InputError(f"{where}: no driver for it (for PostgreSQL: pip install 'coactbench[postgresql]')") from None
    except (sa.exc.OperationalError, sa.exc.InterfaceError) as exc:
        reason = str(exc.orig).strip().splitlines()[0] if exc.orig else str(exc)
        raise InputError(f"{where}: cannot open the catalog ({reason})") from None
    return engine


@dataclass
class IndexReport:
    added: list[str] = field(default_factory=list)
    updated: list[str] = field(default_factory=list)
    skipped: int = 0
    problems: list[tuple[str, str]] = field(default_factory=list)  # (path, reason)


def _candidates(paths: Iterable[Path]) -> Iterator[tuple[str, Path]]:
    """('run', file) and ('calibration', folder) under each path, in a stable order."""
    for path in paths:
        path = Path(path)
        if path.is_file():
            if path.name == CALIBRATION_FILE:
                yield "calibration", path.parent
            else:
                yield "run", path
            continue
        if not path.is_dir():
            raise InputError(f"{path}: no such file or folder")
        for found in sorted(path.rglob("*")):
            if found.name.startswith("."):
                continue
            if found.suffix == ".h5" and found.is_file():
                yield "run", found
            elif found.name == CALIBRATION_FILE:
                yield "calibration", found.parent


@dataclass(frozen=True)
class _Read:
    """A file to read (in a worker, or here): what its record and hashes need."""

    entry_type: str
    path: str
    calibration_id: str | None
    with_side: bool  # the run's analysis file exists: hash it too


_Outcome = tuple[Record, str, str | None] | str  # (record, its file's SHA-256, its analysis's) or why not


def _read(job: _Read) -> _Outcome:
    """A file's record and SHA-256 (and its analysis's), or the reason it cannot be read; reads, never writes."""
    path = Path(job.path)
    try:
        if job.entry_type == "calibration":
            record, main = calibration_record(path), path / CALIBRATION_FILE
        else:
            record, main = run_record(path, calibration_id=job.calibration_id), path
        sha_main = file_sha256(main)
        sha_side = file_sha256(analysis_path(path)) if job.with_side else None
    except (InputError, OSError) as exc:
        return str(exc).removeprefix(f"{path}: ") if isinstance(exc, InputError) else str(exc)
    return record, sha_main, sha_side


@dataclass(frozen=True)
class _Planned:
    key: str
    old: dict[str, Any] | None
    stat_main: tuple[int, int] | None
    stat_side: tuple[int, int] | None
    calibration_id: str | None
    read: _Read | None  # None: unchanged since it was recorded, nothing to read


class _Indexer:
    def __init__(self, conn: Connection, host: str):
        self.conn, self.host = conn, host
        rows = conn.execute(sa.select(schema.entries).where(schema.entries.c.host == host)).mappings().all()
        self.known = {row["path"]: dict(row) for row in rows}
        self.report = IndexReport()

    def plan(self, entry_type: str, path: Path, campaign_of: dict[Path, str]) -> _Planned:
        """What indexing `path` takes: its stat against the entry recorded, and the read if it changed."""
        key = str(path.absolute())
        main = path / CALIBRATION_FILE if entry_type == "calibration" else path
        side = None if entry_type == "calibration" else path.with_name(path.name.removesuffix(".h5") + ".analysis.json")
        old = self.known.get(key)
        stat_main, stat_side = file_identity(main), (file_identity(side) if side is not None else None)
        cal = campaign_of.get(path.parent) if entry_type == "run" else None
        read = None
        if old is None or not self._unchanged(old, stat_main, stat_side):
            read = _Read(entry_type, str(path), cal, side is not None and stat_side is not None)
        return _Planned(key, old, stat_main, stat_side, cal, read)

    def apply(self, planned: _Planned, outcome: _Outcome | None) -> None:
        """Record a planned file: `outcome` is its read (None when its stat says it is unchanged)."""
        key, old, stat_main, stat_side = planned.key, planned.old, planned.stat_main, planned.stat_side
        if outcome is None:
            assert old is not None
            cal = planned.calibration_id
            if cal is not None and old["calibration_id"] != cal:  # its campaign finished since
                self.conn.execute(
                    sa.update(schema.entries).where(schema.entries.c.id == old["id"]).values(calibration_id=cal)
                )
            self.report.skipped += 1
            return
        if isinstance(outcome, str):
            self._problem(key, outcome)
            return
        record, sha_main, sha_side = outcome
        self.conn.execute(
            sa.delete(schema.problems).where(schema.problems.c.host == self.host, schema.problems.c.path == key)
        )
        if old is not None and old["file_sha256"] == sha_main and old["analysis_sha256"] == sha_side:
            self._touch(old["id"], stat_main, stat_side)  # the same bytes, touched: nothing to read again
            self.report.skipped += 1
            return
        self._write(key, record, old, (sha_main, stat_main), (sha_side, stat_side))

    @staticmethod
    def _unchanged(old: dict[str, Any], stat_main, stat_side) -> bool:
        if stat_main is None or (old["file_size"], old["file_mtime_ns"]) != stat_main:
            return False
        side = (old["analysis_size"], old["analysis_mtime_ns"]) if old["analysis_size"] is not None else None
        return side == stat_side or (old["entry_type"] == "calibration")

    def _touch(self, pk: int, stat_main, stat_side) -> None:
        self.conn.execute(
            sa.update(schema.entries).where(schema.entries.c.id == pk).values(**self._stat_values(stat_main, stat_side))
        )

    @staticmethod
    def _stat_values(stat_main, stat_side) -> dict[str, Any]:
        return {
            "file_size": stat_main[0],
            "file_mtime_ns": stat_main[1],
            "analysis_size": stat_side[0] if stat_side else None,
            "analysis_mtime_ns": stat_side[1] if stat_side else None,
        }

    def _write(self, key: str, record: Record, old, main, side) -> None:
        values = {
            **record.fields,
            "entry_type": record.entry_type,
            "host": self.host,
            "path": key,
            "file_sha256": main[0],
            "analysis_sha256": side[0],
            "indexed_utc": utc_now(),
            **self._stat_values(main[1], side[1] if side[0] else None),
        }
        if old is None:
            inserted = self.conn.execute(sa.insert(schema.entries).values(**values)).inserted_primary_key
            assert inserted is not None  # an insert into a table with a primary key
            pk = inserted[0]
            self.report.added.append(key)
        else:
            pk = old["id"]
            self.conn.execute(sa.delete(schema.results).where(schema.results.c.entry == pk))
            self.conn.execute(sa.update(schema.entries).where(schema.entries.c.id == pk).values(**values))
            self.report.updated.append(key)
        rows = [{"entry": pk, **vars(r)} for r in record.results]
        if rows:
            self.conn.execute(sa.insert(schema.results), rows)

    def _problem(self, key: str, reason: str) -> None:
        self.conn.execute(
            sa.delete(schema.problems).where(schema.problems.c.host == self.host, schema.problems.c.path == key)
        )
        self.conn.execute(
            sa.insert(schema.problems).values(host=self.host, path=key[:1000], reason=reason, seen_utc=utc_now())
        )
        self.report.problems.append((key, reason))


# Reading a file for the catalog (its attributes, rig and analysis, and its SHA-256) takes about 5 ms and
# 2.5 ms a MB; a pool costs a fork server's start (~0.3 s of imports) and its workers. Below this estimate
# of the reading left to do, the files are read here whatever `jobs` says (benchmarks/bench_parallel_analyze.py).
POOL_FROM_S = 1.0
_READ_FIXED_S, _READ_PER_BYTE_S = 0.005, 2.5e-9
_PRELOAD = ("coactbench.catalog.store",)


def _reading_s(job: _Read) -> float:
    """An estimate of a file's reading time, from its size."""
    path = Path(job.path) / CALIBRATION_FILE if job.entry_type == "calibration" else Path(job.path)
    st = file_identity(path)
    return _READ_FIXED_S + (st[0] if st else 0) * _READ_PER_BYTE_S


def index_paths(engine: Engine, paths: Iterable[Path], *, host: str | None = None, jobs: int = 1) -> IndexReport:
    """Index every run file and calibration folder under `paths` (in one transaction).

    The files that changed are read on up to `jobs` processes when there is enough to read (POOL_FROM_S);
    the database is written here, in the files' order, so the catalog is the same whatever `jobs`.
    """
    from ..pool import map_in_order

    found = list(_candidates(paths))
    # a campaign's runs carry the campaign's calibration id
    campaign_of: dict[Path, str] = {}
    for entry_type, path in found:
        if entry_type == "calibration":
            try:
                campaign_of[path] = calibration_id_of(read_calibration(path))
            except InputError:
                pass  # recorded as a problem when the folder itself is indexed
    with engine.begin() as conn:
        indexer = _Indexer(conn, host or socket.gethostname())
        planned = [indexer.plan(entry_type, path, campaign_of) for entry_type, path in found]
        reads = [p.read for p in planned if p.read is not None]
        costs = [_reading_s(job) for job in reads]
        if jobs > 1 and sum(costs) < POOL_FROM_S:
            jobs = 1
        # the largest files to the pool first; this process reads from the smallest while the pool starts
        outcomes = map_in_order(_read, reads, jobs=jobs, preload=_PRELOAD, costs=costs)
        try:
            for p in planned:
                indexer.apply(p, next(outcomes) if p.read is not None else None)
        finally:
            outcomes.close()
    return indexer.report


def instruments_of(row: dict[str, Any]) -> dict[str, str]:
    try:
        value = json.loads(row.get("instruments") or "{}")
    except ValueError:
        return {}
    return value if isinstance(value, dict) else {}
