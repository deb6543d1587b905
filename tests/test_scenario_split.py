"""The split backend (issue 11): the same scenario files against `sitl up --lockstep` over real
Zenoh and real UDP MAVLink give the embedded backend's verdicts. One fast scenario in the
default suite; every shipped scenario under `-m slow`."""
from __future__ import annotations

import pytest

from gcs_tools.scenario_tests.runner import expand, run_all, shipped_files

SHIPPED = {f.stem: f for f in shipped_files()}


def _both(files, jobs=1):
    embedded = run_all(expand(files, "embedded"), jobs=jobs)
    split = run_all(expand(files, "split"), jobs=jobs)
    return embedded, split


def _same_verdicts(embedded, split):
    assert [r["name"] for r in embedded] == [r["name"] for r in split]
    for e, s in zip(embedded, split):
        assert s["backend"] == "split" and e["backend"] == "embedded"
        assert not s["error"], s["error"]
        verdict_e = {c["name"]: c["passed"] for c in e["checks"]}
        verdict_s = {c["name"]: c["passed"] for c in s["checks"]}
        assert verdict_s == verdict_e, (e["name"], [c["detail"] for c in s["checks"]])
        assert s["passed"] == e["passed"]


def test_motor_failure_split_has_the_embedded_verdicts():
    """The failure detector's termination over Zenoh and UDP: the same failsafe, within the same
    limit, the same landing; the times agree to a few step boundaries."""
    embedded, split = _both([SHIPPED["motor_failure"]])
    _same_verdicts(embedded, split)
    (e,), (s,) = embedded, split
    assert e["passed"] and s["passed"]
    assert abs(s["values"]["failsafe"] - e["values"]["failsafe"]) < 0.1
    assert abs(s["values"]["landed_disarmed"] - e["values"]["landed_disarmed"]) < 0.5
    assert s["digest"] != e["digest"]         # a different log: real datagrams, other timing


@pytest.mark.slow
def test_every_shipped_scenario_split_has_the_embedded_verdicts():
    embedded, split = _both(list(SHIPPED.values()), jobs=2)
    _same_verdicts(embedded, split)
    assert all(r["passed"] for r in split)
