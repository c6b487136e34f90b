"""The catalog's speed and the control chart's false alarms: prints its figures, asserts nothing.

- `catalog index` of 200 small run files (written with RunWriter, a third of them analysed),
  the first time (goal < 10 s) and again (goal < 1 s), on SQLite and, when
  $COACTBENCH_TEST_PG_URL names a server (.ci/run starts one), on PostgreSQL;
- the share of in-control series (independent normal values) on which any Nelson rule fires,
  with the centre and sigma known and with them estimated from a baseline, over 5000 seeds.

    python benchmarks/bench_catalog.py
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coactbench.analysis.control_chart import control_chart, rule_hits
from coactbench.catalog import index_paths, open_catalog
from coactbench.catalog.schema import metadata
from tests.catalog.conftest import write_run


def _fleet(folder: Path, n: int = 200) -> None:
    folder.mkdir()
    for i in range(n):
        kind = ("mls", "step", "virtual_wall")[i % 3]
        results = {"dc_gain": (0.95, "", [0.94, 0.96]), "delay_s": (0.007, "s", None)} if kind == "mls" else None
        write_run(folder / f"run{i:03d}.h5", kind=kind, rig_id=f"rig-{i % 2}", results=results)


def _index_times(url: str, folder: Path) -> tuple[float, float]:
    engine = open_catalog(url)
    start = time.perf_counter()
    first = index_paths(engine, [folder])
    t1 = time.perf_counter() - start
    start = time.perf_counter()
    again = index_paths(engine, [folder])
    t2 = time.perf_counter() - start
    assert len(first.added) == 200 and again.skipped == 200
    engine.dispose()
    return t1, t2


def _false_alarms(n: int, baseline: int, seeds: int = 5000) -> tuple[float, float]:
    known = estimated = 0
    for s in range(seeds):
        x = np.random.default_rng(s).standard_normal(n)
        known += any(flags.any() for flags in rule_hits(x, 0.0, 1.0).values())
        estimated += control_chart(x, baseline).first is not None
    return known / seeds, estimated / seeds


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "runs"
        _fleet(folder)
        t1, t2 = _index_times(f"sqlite:///{Path(tmp) / 'catalog.sqlite'}", folder)
        print(f"SQLite:     index 200 runs {t1:.2f} s (goal < 10 s), again {t2:.3f} s (goal < 1 s)")
        url = os.environ.get("COACTBENCH_TEST_PG_URL")
        if url:
            import sqlalchemy as sa

            engine = sa.create_engine(url)
            with engine.begin() as conn:
                metadata.drop_all(conn)
            engine.dispose()
            t1, t2 = _index_times(url, folder)
            print(f"PostgreSQL: index 200 runs {t1:.2f} s (goal < 10 s), again {t2:.3f} s (goal < 1 s)")
        else:
            print("PostgreSQL: skipped ($COACTBENCH_TEST_PG_URL is not set)")
    for n, baseline in ((12, 6), (25, 10)):
        known, estimated = _false_alarms(n, baseline)
        print(
            f"in-control series of {n} points: any rule fires on {known:.1%} with centre and sigma known, "
            f"{estimated:.1%} with them estimated from the first {baseline}"
        )


if __name__ == "__main__":
    main()
