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
from ..storage.files import utc_now
from . import schema
from .hook import DEFAULT_PATH, ENV
from .records import CALIBRATION_FILE, Record, calibration_id_of, calibration_record, read_calibration, run_record
from .records import sha256_of as file_sha256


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


def _stat(path: Path) -> tuple[int, int] | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return st.st_size, st.st_mtime_ns


class _Indexer:
    def __init__(self, conn: Connection, host: str):
        self.conn, self.host = conn, host
        rows = conn.execute(sa.select(schema.entries).where(schema.entries.c.host == host)).mappings().all()
        self.known = {row["path"]: dict(row) for row in rows}
        self.report = IndexReport()

    def one(self, entry_type: str, path: Path, campaign_of: dict[Path, str]) -> None:
        key = str(path.absolute())
        main = path / CALIBRATION_FILE if entry_type == "calibration" else path
        side = None if entry_type == "calibration" else path.with_name(path.name.removesuffix(".h5") + ".analysis.json")
        old = self.known.get(key)
        stat_main, stat_side = _stat(main), (_stat(side) if side is not None else None)
        if old is not None and self._unchanged(old, stat_main, stat_side):
            cal = campaign_of.get(path.parent) if entry_type == "run" else None
            if entry_type == "run" and cal is not None and old["calibration_id"] != cal:  # its campaign finished since
                self.conn.execute(
                    sa.update(schema.entries).where(schema.entries.c.id == old["id"]).values(calibration_id=cal)
                )
            self.report.skipped += 1
            return
        try:
            record = (
                calibration_record(path)
                if entry_type == "calibration"
                else run_record(path, calibration_id=campaign_of.get(path.parent))
            )
            sha_main = file_sha256(main)
            sha_side = file_sha256(side) if side is not None and stat_side is not None else None
        except (InputError, OSError) as exc:
            self._problem(key, str(exc).removeprefix(f"{path}: ") if isinstance(exc, InputError) else str(exc))
            return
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


def index_paths(engine: Engine, paths: Iterable[Path], *, host: str | None = None) -> IndexReport:
    """Index every run file and calibration folder under `paths` (in one transaction)."""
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
        for entry_type, path in found:
            indexer.one(entry_type, path, campaign_of)
    return indexer.report


def instruments_of(row: dict[str, Any]) -> dict[str, str]:
    try:
        value = json.loads(row.get("instruments") or "{}")
    except ValueError:
        return {}
    return value if isinstance(value, dict) else {}
