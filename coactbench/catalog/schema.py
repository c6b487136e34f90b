"""The catalog's tables (SQLAlchemy Core), its schema version and the migrations that bring an older catalog up to it.

One schema serves SQLite (`runs/catalog.sqlite`, one workstation) and PostgreSQL (a lab's shared
server): only portable types (text, 64-bit integers, double precision), timestamps as ISO 8601
UTC text (which sorts as time does on both), JSON as text. `catalog_meta` holds
`schema_version`; `open_catalog` creates a new catalog at SCHEMA_VERSION, runs MIGRATIONS[v]
(v -> v + 1, each in its own transaction) on an older one, and refuses a newer one rather than
misread it.
"""

from __future__ import annotations

from collections.abc import Callable

import sqlalchemy as sa
from sqlalchemy.engine import Connection, Engine

from ..errors import InputError

SCHEMA_VERSION = 1
# version v -> a function that takes a catalog at v to v + 1 (on one connection, in a transaction)
MIGRATIONS: dict[int, Callable[[Connection], None]] = {}

metadata = sa.MetaData()

meta = sa.Table(
    "catalog_meta",
    metadata,
    sa.Column("key", sa.String(64), primary_key=True),
    sa.Column("value", sa.String(200), nullable=False),
)

# one row per run file or calibration folder, on the host that indexed it
entries = sa.Table(
    "entries",
    metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("entry_type", sa.String(16), nullable=False),  # run | calibration
    sa.Column("entry_id", sa.String(64), nullable=False),  # the run_id, or the calibration's id
    sa.Column("host", sa.String(255), nullable=False),
    sa.Column("path", sa.Text, nullable=False),
    sa.Column("file_sha256", sa.String(64), nullable=False),  # the run file, or calibration.json
    sa.Column("file_size", sa.BigInteger, nullable=False),
    sa.Column("file_mtime_ns", sa.BigInteger, nullable=False),
    sa.Column("analysis_sha256", sa.String(64)),  # a run's analysis file, when it has one
    sa.Column("analysis_size", sa.BigInteger),
    sa.Column("analysis_mtime_ns", sa.BigInteger),
    sa.Column("analysis", sa.String(16)),  # a run's: current, stale, none
    sa.Column("kind", sa.String(64)),
    sa.Column("name", sa.String(200)),
    sa.Column("rig_id", sa.String(200)),
    sa.Column("instruments", sa.Text),  # JSON: role -> serial
    sa.Column("status", sa.String(32)),
    sa.Column("status_reason", sa.Text),
    sa.Column("device", sa.String(32)),
    sa.Column("operator", sa.String(200)),
    sa.Column("started_utc", sa.String(32)),
    sa.Column("ended_utc", sa.String(32)),
    sa.Column("protocol_sha256", sa.String(64)),  # a calibration's: its campaign's
    sa.Column("samples_sha256", sa.String(64)),
    sa.Column("seed", sa.BigInteger),
    sa.Column("software_version", sa.String(32)),
    sa.Column("calibration_id", sa.String(64)),  # a run made by a campaign: the campaign's calibration id
    sa.Column("decision", sa.String(16)),  # the worst verdict (pass, marginal, fail), none, or a calibration's
    sa.Column("indexed_utc", sa.String(32), nullable=False),
    sa.UniqueConstraint("host", "path", name="uq_entries_host_path"),
)
sa.Index("ix_entries_rig_kind_started", entries.c.rig_id, entries.c.kind, entries.c.started_utc)
sa.Index("ix_entries_entry_id", entries.c.entry_id)

# every scalar result of an entry: a run's value with its 95 % interval, a calibration's mean with U
results = sa.Table(
    "results",
    metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("entry", sa.Integer, sa.ForeignKey("entries.id", ondelete="CASCADE"), nullable=False),
    sa.Column("name", sa.String(100), nullable=False),
    sa.Column("kind", sa.String(64)),
    sa.Column("protocol", sa.String(200)),
    sa.Column("value", sa.Double),
    sa.Column("unit", sa.String(32), nullable=False),
    sa.Column("ci_low", sa.Double),
    sa.Column("ci_high", sa.Double),
    sa.Column("u_expanded", sa.Double),  # U (a calibration), or half the 95 % interval (a run)
    sa.Column("k", sa.Double),
    sa.Column("limit_min", sa.Double),
    sa.Column("limit_max", sa.Double),
    sa.Column("verdict", sa.String(16)),  # pass, marginal, fail; null when nothing judged it
)
sa.Index("ix_results_name", results.c.name, results.c.entry)

# files that could not be indexed, and why (cleared once they index)
problems = sa.Table(
    "problems",
    metadata,
    sa.Column("host", sa.String(255), primary_key=True),
    sa.Column("path", sa.String(1000), primary_key=True),
    sa.Column("reason", sa.Text, nullable=False),
    sa.Column("seen_utc", sa.String(32), nullable=False),
)


def schema_version(conn: Connection) -> int | None:
    """The catalog's version; None for an empty database. A database with other tables only is refused."""
    names = set(sa.inspect(conn).get_table_names())
    if meta.name not in names:
        if entries.name in names:
            raise InputError("the database holds an `entries` table but no catalog_meta: not a coactbench catalog")
        return None
    row = conn.execute(sa.select(meta.c.value).where(meta.c.key == "schema_version")).first()
    if row is None:
        raise InputError("the catalog has no schema_version in catalog_meta; it is damaged")
    return int(row[0])


def _set_version(conn: Connection, version: int) -> None:
    conn.execute(sa.delete(meta).where(meta.c.key == "schema_version"))
    conn.execute(sa.insert(meta).values(key="schema_version", value=str(version)))


def upgrade(engine: Engine, where: str) -> int:
    """Create the catalog, or migrate it to SCHEMA_VERSION; returns the version it was at (0: new)."""
    with engine.begin() as conn:
        found = schema_version(conn)
        if found is None:
            metadata.create_all(conn)
            _set_version(conn, SCHEMA_VERSION)
            return 0
    if found > SCHEMA_VERSION:
        raise InputError(
            f"{where}: catalog schema version {found} is newer than this coactbench reads ({SCHEMA_VERSION}); "
            f"upgrade coactbench"
        )
    for version in range(found, SCHEMA_VERSION):
        if version not in MIGRATIONS:
            raise InputError(f"{where}: no migration from catalog schema version {version}")
        with engine.begin() as conn:
            MIGRATIONS[version](conn)
            _set_version(conn, version + 1)
    return found
