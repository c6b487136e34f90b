"""Whatever text a protocol file holds, loading it ends in a protocol or in InputErrors lines
of the form `file:line: field: what`, never in another exception."""

from __future__ import annotations

import re

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coactbench.errors import InputErrors
from coactbench.protocol import protocol_from_text
from coactbench.rig import load_rig
from tests.conftest import PROTOCOLS

RIG = load_rig().config
LINE = re.compile(r"^<fuzz>:\d+: \S.*: .+")
EXAMPLE = yaml.safe_load((PROTOCOLS / "wall.yaml").read_text())

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-(10**6), 10**6), st.floats(allow_nan=True), st.text(max_size=12)
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=8), inner, max_size=3)),
    max_leaves=8,
)


def _check(text: str) -> None:
    try:
        protocol_from_text(text, RIG, "<fuzz>")
    except InputErrors as exc:
        assert exc.problems
        for line in exc.problems:
            assert LINE.match(line), line


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=200))
def test_arbitrary_text(text):
    _check(text)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.sampled_from(sorted(EXAMPLE)),
    values,
    st.sampled_from(["step", "mls", "free_space", "clearance_sweep", "virtual_wall", "multisine", "z_width"]),
)
def test_an_example_with_one_key_changed(key, value, kind):
    data = dict(EXAMPLE, kind=kind)
    data[key] = value
    _check(yaml.safe_dump(data, sort_keys=False))
