"""What the whole suite shares: the helpers on the import path, and processes started once
per module where a module's tests can share them.

Tests are grouped by layer (tests/quadwire, tests/sitl, tests/autopilot/{control, vehicle,
mavlink, logs}, tests/gcs_tools, tests/system for the process and split tests); the helpers
(tests/helpers: `mavlink_helpers`, `sitl_process`) and every test folder are importable by
bare name, as they were when tests/ was flat (``from mavlink_helpers import Driver``,
``from test_split import spawn``).

Before the workers start, the flight code's kernels are compiled once on every core
(`pytest_sessionstart`, `gcs warmup`; ``QP_WARMUP=0`` skips it).

The files run longest first (`pytest_collection_modifyitems`, with pyproject's
``--no-loadscope-reorder``): xdist hands out whole files (``--dist loadfile``) in collection
order, and by its own order (most tests first) the one-test system files that run 15-35 s each
came last, one worker idling while the other ran them. A file's seconds are those of
tests/file_seconds.json (the sum of its tests in session 20's ``--durations=200``, under load:
only the order matters), else 0.18 s a test; re-measure when a file's cost moves.

Fixtures
--------
standalone_sitl
    One one-process SITL (``python -m gcs_tools.standalone``, speed 5, EKF-LQR, no logs) for
    the tests of one module that fly it one after the other, each from the ground disarmed;
    yields ``(process, gcs_port, api_port)`` and kills the process after the module. Starting
    it costs a few seconds of numba warm-up, paid once a module instead of once a test.
mavsdk4
    MAVSDK 4.x for the session (tests/helpers/mavsdk4.py): installed once into the pytest cache
    beside the 3.x of this interpreter; ``mavsdk4.run(client, *args)`` runs a 4.x client script
    (tests/system/mavsdk4_clients) and returns what it measured. Fails when 4.x cannot be
    installed; skips only when pip is told to be offline (``PIP_NO_INDEX``).

The default suite and `slow`
----------------------------
The default run (`python -m pytest -q`, pyproject's ``-m 'not slow'``) keeps every feature
covered at least once; a test is marked ``slow`` only when a faster default test covers its
behaviour, with the reason in a comment beside the mark (``python -m pytest -m slow`` runs them).
Of a parametrised sweep one representative case stays in the default run. A process is
shared through a module-scoped fixture unless its tests kill, pause or fault it; tests that
share one leave the vehicle on the ground, disarmed.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

# One BLAS thread a process (issue 23): the suite runs a process per core (xdist's workers, the
# vehicles they start), and OpenBLAS's own threads, one per core in each, spin against them: the
# control tests' eigenvalue and design work took 80.6 s with them and 48.6 s without on this
# 2-core host (tests/autopilot/control, -n 2). Set before numpy is first imported; the workers
# and every subprocess inherit it. An explicit setting is kept.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

TESTS = Path(__file__).resolve().parent
for _folder in [TESTS / "helpers", *sorted(p for p in TESTS.rglob("*") if p.is_dir()
                                            and not p.name.startswith((".", "__")) and p.name != "helpers")]:
    if str(_folder) not in sys.path:
        sys.path.append(str(_folder))


def pytest_sessionstart(session):
    """Compile the flight code's kernels once, on every core, before xdist's workers start
    (`gcs_tools.warmup`; runs before xdist's own sessionstart, which is trylast). On a fresh clone
    the workers compiled the same kernels side by side (the navigation EKF's window, 45-60 s
    each) and the vehicles they spawned before the cache was written a third time. With the
    cache warm it costs the import of the flight code (2-3 s). ``QP_WARMUP=0`` skips it."""
    config = session.config
    if hasattr(config, "workerinput") or os.environ.get("QP_WARMUP", "1") == "0":
        return
    from gcs_tools.warmup import warm_up
    reporter = config.pluginmanager.get_plugin("terminalreporter")
    wall = warm_up(progress=lambda line: reporter.write_line(line) if reporter else None)
    if reporter is not None and wall > 5.0:
        reporter.write_line(f"warm-up: the kernels compiled in {wall:.0f} s (gcs warmup)")


SECONDS_A_TEST = 0.18
"""[s] the cost of a test of a file not in tests/file_seconds.json (that run's average beyond its
200 slowest, same load)."""


@pytest.hookimpl(trylast=True)   # after `-m`/`-k` deselected: the counts are of the tests that run
def pytest_collection_modifyitems(session, config, items):
    """The files longest first, each file's tests in their order (a stable sort)."""
    import json

    listed = json.loads((TESTS / "file_seconds.json").read_text())
    count: dict[str, int] = {}
    for item in items:
        count[item.location[0]] = count.get(item.location[0], 0) + 1

    def seconds(item) -> float:
        path = item.location[0]   # relative to the rootdir: "tests/..."
        return listed.get(path.removeprefix("tests/"), SECONDS_A_TEST * count[path])
    items.sort(key=lambda item: -seconds(item))


@pytest.fixture(scope="module")
def standalone_sitl():
    from sitl_process import standalone

    with standalone(speed=5.0) as server:
        yield server


@pytest.fixture(scope="session")
def mavsdk4(request, tmp_path_factory):
    from mavsdk4 import Mavsdk4, Mavsdk4Unavailable, install

    cache = request.config.cache.mkdir("mavsdk4") if getattr(request.config, "cache", None) is not None \
        else tmp_path_factory.getbasetemp().parent / "quadpilot-mavsdk4"   # -p no:cacheprovider: kept too
    try:
        folder, version = install(Path(cache))
    except Mavsdk4Unavailable as e:
        if e.offline:
            pytest.skip(f"MAVSDK 4.x client tests: pip is offline (PIP_NO_INDEX) and no 4.x is cached: {e}")
        pytest.fail(str(e), pytrace=False)
    return Mavsdk4(folder, version)
