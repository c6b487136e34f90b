"""Any number the schema accepts either runs or is refused before the motor is enabled (issue 12, class 3).

Each example protocol gets one of its numbers (top-level or nested, a list item too) replaced by
a number hypothesis draws, finite or not, tiny or huge. The protocol is then loaded against the
built-in rig: a refusal must be InputErrors lines. An accepted protocol is run on the simulated
rig for at most its first 1 s (then a SIGTERM asks it to stop, as a user would): it must either
end through the runner's own way out (complete, or aborted by the request, with its file marked)
or be refused by the runner (InputError) with the motor never enabled. An internal error fails.
"""

from __future__ import annotations

import math
import os
import signal

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coactbench.backends import open_devices
from coactbench.errors import InputError, InputErrors, Interrupted
from coactbench.protocol import protocol_from_text
from coactbench.rig import load_rig
from coactbench.runner import run_protocol
from coactbench.storage import read_run
from tests.conftest import PROTOCOLS

RIG = load_rig()
RUN_FOR_S = 1.0
# the one-run kinds (z_width is a sweep of such runs, each its own virtual_wall-like contact)
EXAMPLES = {
    name: yaml.safe_load((PROTOCOLS / f"{name}.yaml").read_text(encoding="utf-8"))
    for name in ("step", "mls", "free", "sweep", "wall", "multisine")
}


def _number_paths(node, path=()):
    """Every number in a YAML document, as its key path."""
    if isinstance(node, bool):
        return
    if isinstance(node, (int, float)):
        yield path
    elif isinstance(node, dict):
        for key, value in node.items():
            yield from _number_paths(value, (*path, key))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from _number_paths(value, (*path, i))


PATHS = [(name, path) for name, doc in EXAMPLES.items() for path in _number_paths(doc)]

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e4, 1e4),
    st.integers(-(10**12), 10**12),
    st.sampled_from([0, 1e-320, -0.0, 1e300, 5e-324, 2**53 + 1]),
)


def _replaced(doc, path, value):
    doc = yaml.safe_load(yaml.safe_dump(doc))  # a deep copy
    node = doc
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = value
    return doc


def _run_briefly(loaded, tmp_path):
    """Run for at most RUN_FOR_S simulated seconds; returns (outcome, enabled ever)."""
    devices = open_devices("sim", RIG, loaded.model, RIG.config.sim.seed)
    enabled = []
    enable, wait_until = devices.usm.enable, devices.clock.wait_until
    asked = []

    def recorded_enable():
        enabled.append(True)
        enable()

    def wait(t_s):
        if t_s >= RUN_FOR_S and not asked:
            asked.append(t_s)
            os.kill(os.getpid(), signal.SIGTERM)  # taken by the runner's StopRequests, polled next tick
        return wait_until(t_s)

    devices.usm.enable, devices.clock.wait_until = recorded_enable, wait
    path = tmp_path / f"run-{len(list(tmp_path.iterdir()))}.h5"
    try:
        result = run_protocol(loaded, RIG, devices, path, seed=RIG.config.sim.seed)
    except InputError:
        assert not enabled and not path.exists()  # refused before anything moved or was written
        return "refused", False
    except Interrupted:
        assert read_run(path).status == "aborted"
        return "stopped", bool(enabled)
    assert result.status in ("complete", "aborted", "failed"), result
    assert read_run(path).status == result.status
    assert result.status == "complete" or result.reason  # a run that did not complete says why
    return result.status, bool(enabled)


# near the example's own value too, where most numbers pass the schema and the run is what is tried
scales = st.sampled_from([0.0, 1e-9, 0.01, 0.3, 0.9, 1.1, 3.0, 30.0, 1e6, -1.0])


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
)
@given(st.sampled_from(PATHS), st.one_of(numbers, scales.map(lambda s: ("scale", s))))
def test_any_number_the_schema_accepts_runs_or_is_refused_before_the_motor_moves(tmp_path, where, drawn):
    name, path = where
    value = drawn
    if isinstance(drawn, tuple):  # a multiple of the example's value
        original = EXAMPLES[name]
        for part in path:
            original = original[part]
        value = original * drawn[1]
    text = yaml.safe_dump(_replaced(EXAMPLES[name], path, value), sort_keys=False)
    try:
        loaded = protocol_from_text(text, RIG.config, "<numbers>")
    except InputErrors as exc:
        assert exc.problems and all(p.startswith("<numbers>:") for p in exc.problems)
        return
    if isinstance(value, float) and not math.isfinite(value):
        raise AssertionError(f"{name}: {path} = {value} was accepted")  # never: NaN and infinity are refused
    _run_briefly(loaded, tmp_path)
