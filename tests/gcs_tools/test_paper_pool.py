"""`gcs paper`'s flights flown ahead in other processes (`gcs_tools.paper_pool`, issue 23): local
worker processes and a real Dask cluster (the `cluster` fixture of test_scenario_dask: a
`dask scheduler` and two `dask worker` processes) give the results of flying here, to the bit."""
from __future__ import annotations

import os
import shutil

import pytest
from test_scenario_dask import cluster  # noqa: F401  (the fixture)

from gcs_tools import paper, tuning
from gcs_tools.paper_flights import load_scenario
from gcs_tools.paper_pool import FlightPool, PlotTask, PointTask, RowTask
from gcs_tools.simulate import simulate


def _refuse_tuning(line):
    raise AssertionError(f"not in the shipped cache gcs_tools/tuned/: {line}")


@pytest.fixture
def tasks(monkeypatch, tmp_path):
    monkeypatch.setattr(tuning, "USER_CACHE", tmp_path / "user-cache")
    sc = load_scenario("surveillance")
    out = []
    for c in paper.CONTROLLERS:
        g = paper.retuned_gains(sc, c, "fault_free_gains", "command", progress=_refuse_tuning)
        out += [RowTask(sc, c, g, "command", True), PointTask(sc, c, g, "command", 0.6, paper.RATE_BOUND)]
    return out


def _same(a, b):
    """Results equal to the bit (NaN where the other has NaN)."""
    ra, rb = a[0], b[0]
    da = ra if isinstance(ra, dict) else ra.to_json()
    db = rb if isinstance(rb, dict) else rb.to_json()
    return set(da) == set(db) and all(da[k] == db[k] or (da[k] != da[k] and db[k] != db[k]) for k in da)


@pytest.mark.parametrize("warm_up", [False, True], ids=["first-flights-compile", "warm-up-first"])
def test_local_processes_fly_what_this_process_flies(tasks, warm_up):
    # warm_up: `gcs paper`'s way, the processes started and compiling (`CompileTask`, the locks
    # of `kernels_ready`) before the flights are known
    pool = FlightPool()
    lines = []
    if warm_up:
        pool.warm_up(paper.CONTROLLERS, jobs=2)
        assert pool._executor is not None and len(pool._warm) == 2
    pool.run(tasks, jobs=2, progress=lines.append)
    assert len(pool) == len(tasks) and lines[-1].startswith(f"  flights ahead on 2 processes: {len(tasks)}/")
    for t in tasks:
        assert _same(pool.get(t), t())
    assert pool.flown_here == 0
    diverged = [pool.get(t)[0] for t in tasks if isinstance(t, RowTask)]
    assert any(r["diverged"] for r in diverged)  # fault-free gains with the fault: a flight that stops early
    assert pool._executor is None and not pool._warm  # run ends the processes


@pytest.mark.skipif(shutil.which("dask") is None, reason="the dask CLI is not installed")
@pytest.mark.slow
def test_a_dask_cluster_flies_what_this_process_flies(tasks, cluster):  # noqa: F811
    address, worker_pids = cluster
    pool = FlightPool()
    pool.run(tasks, scheduler=address, progress=lambda line: None)
    assert os.getpid() not in worker_pids
    for t in tasks:
        assert _same(pool.get(t), t())
    assert pool.flown_here == 0


def test_one_process_or_a_scheduler_starts_nothing_ahead():
    pool = FlightPool()
    pool.warm_up(paper.CONTROLLERS, jobs=1)
    pool.warm_up(paper.CONTROLLERS, jobs=2, scheduler="tcp://127.0.0.1:1")  # its workers compile at their first flight
    assert pool._executor is None and not pool._warm


def test_paper_tasks_cover_every_flight_of_the_report():
    # The report without the sweeps and plots asks for 2 modes x (24 Table 3 flights + 4 of the
    # decomposition) + 8 of the n_a sweep, of which the scenario file's own width (2 flights) is
    # Table 3's lemniscate with the fault, flown once; with them 2 x 84 sweep points and 4 plot
    # sets more, less the flights measured twice: the 2 x 4 rows of the full fault in the swept
    # gain sets (their sweep points at scale 1 carry them, one flight for both), the 2 x 4 rows
    # without it (the points at scale 0) and the plot sets' 8 rows, 4 of them also sweep points
    # (the plots' flights carry them).
    small = paper.paper_tasks(paper.OMEGA_D_MODES, paper.TUNE_BUDGET, _refuse_tuning, False, True, None)
    assert len(small) == 2 * 28 + 8 and len({t.key() for t in small}) == len(small) - 2
    full = paper.paper_tasks(paper.OMEGA_D_MODES, paper.TUNE_BUDGET, _refuse_tuning, True, True, "out")
    keys = {t.key() for t in full}
    carried = {k for t in full for k in getattr(t, "carries", tuple)()}
    # and the 2 x 4 rows without the fault in the swept gain sets (their sweep points at scale 0)
    assert len(keys) == len(small) - 2 + 2 * 84 + 4 - 8 - 8 - 4 - 4 and len(carried) == 24
    assert {t.key() for t in small} <= keys | carried and not keys & carried


def test_the_last_modes_sweep_is_sent_before_its_table3():
    # `_run_paper` sweeps the last mode and draws its Figure 9 before its Table 3, so that the
    # figure is drawn while the processes fly those rows, sent last; the first mode as before
    full = paper.paper_tasks(paper.OMEGA_D_MODES, paper.TUNE_BUDGET, _refuse_tuning, True, True, "out")
    first, last = paper.OMEGA_D_MODES
    kinds = {m: [type(t).__name__ for t in full if getattr(t, "omega_d_source", None) == m] for m in (first, last)}
    assert kinds[first].index("PointTask") > kinds[first].index("RowTask")
    n_points = kinds[last].count("PointTask")
    assert n_points == 84 and kinds[last][:n_points] == ["PointTask"] * n_points
    assert paper._sweep_first(last, paper.OMEGA_D_MODES) and not paper._sweep_first(first, paper.OMEGA_D_MODES)
    assert not paper._sweep_first(first, (first,))


def test_started_flights_are_waited_for_when_asked_and_dropped_at_close(tasks):
    # `gcs paper` assembles its report while the flights fly: get waits for each one asked for
    pool = FlightPool()
    pool.start(tasks, jobs=2, progress=lambda line: None)
    first = tasks[0]
    assert _same(pool.get(first), first())
    pool.close()  # the others were never asked for: dropped, the processes ended
    assert pool._executor is None and not pool._futures
    assert pool.flown_here == 0 and len(pool) >= 1


def _carried_point(monkeypatch, tmp_path, ctrl, gain_set, mode, scale):
    """A sweep point at `scale` carrying its Table 3 row, flown once: (scenario, gains, carrier, the
    row's task, the point's task, the carrier's result), the carried row and point checked to equal
    those flown apart, to the bit."""
    monkeypatch.setattr(tuning, "USER_CACHE", tmp_path / "user-cache")
    sc = load_scenario("surveillance")
    g = paper.retuned_gains(sc, ctrl, gain_set, mode, progress=_refuse_tuning)
    carrier = PointTask(sc, ctrl, g, mode, scale, paper.RATE_BOUND, row=True)
    row_task, point_task = carrier.row_task(), PointTask(sc, ctrl, g, mode, scale, paper.RATE_BOUND)
    assert carrier.key() == point_task.key() and carrier.carries() == (row_task.key(),)
    carried = carrier()
    assert _same(carried.result, point_task()) and _same(carried.others[row_task.key()], row_task())
    return sc, g, carrier, row_task, point_task, carried


def test_a_sweep_point_of_the_full_fault_carries_its_table3_row(monkeypatch, tmp_path):
    # one flight for both: the row and the point equal those flown apart, to the bit, and a
    # started pool hands out the row from the point's process (nothing flown here)
    sc, g, carrier, row_task, point_task, carried = _carried_point(monkeypatch, tmp_path, "lmi", "fault_free_gains",
                                                                   "acting", 1.0)
    pool = FlightPool()
    pool.start([carrier], jobs=2, progress=lambda line: None)
    assert _same(pool.get(row_task), row_task()) and _same(pool.get(point_task), point_task())
    pool.close()
    assert pool.flown_here == 0
    with pytest.raises(ValueError, match="full fault"):
        PointTask(sc, "lmi", g, "acting", 0.5, paper.RATE_BOUND, row=True)()


def test_the_fault_scaled_by_0_flies_the_flight_without_it(monkeypatch, tmp_path):
    # the sweep's point at scale 0 carries the Table 3 row without the fault (`paper_tasks`): the
    # fault's 0.0 added to the wrench from t_on on leaves every logged number as without it, to
    # the bit, for each controller, omega_d mode and swept gain set the report flies
    monkeypatch.setattr(tuning, "USER_CACHE", tmp_path / "user-cache")
    sc = load_scenario("surveillance")
    fields = ("t", "state", "sample", "command", "setpoints", "wrench", "omega_d", "estimate")
    for mode in paper.OMEGA_D_MODES:
        for gain_set in paper.SWEEP_SETS:
            for c in paper.CONTROLLERS:
                g = paper.retuned_gains(sc, c, gain_set, mode, progress=_refuse_tuning)
                logs = [simulate(sc.plant(seed=0, omega_d_source=mode, **kw),
                                 sc.flight_controller(c, gains=g, inner=sc.inner_factory(c, mode)()), sc.n_steps())
                        for kw in ({"with_fault": False}, {"fault_scale": 0.0})]
                assert not logs[0].diverged and not logs[1].diverged
                for f in fields:
                    a, b = getattr(logs[0], f), getattr(logs[1], f)
                    assert a.tobytes() == b.tobytes(), (mode, gain_set, c, f)


def test_a_sweep_point_of_no_fault_carries_the_row_without_it(monkeypatch, tmp_path):
    sc, g, _carrier, row_task, _point_task, carried = _carried_point(monkeypatch, tmp_path, "ekf_lqr",
                                                                     "retuned_gains", "command", 0.0)
    assert row_task.key() == RowTask(sc, "ekf_lqr", g, "command", with_fault=False).key()
    assert carried.others[row_task.key()][0]["max_error"] == carried.result[0].max_error


def test_a_plot_set_carries_the_rows_and_points_of_its_flights(monkeypatch, tmp_path):
    monkeypatch.setattr(tuning, "USER_CACHE", tmp_path / "user-cache")
    sc = load_scenario("surveillance")
    gains = tuple((c, paper.retuned_gains(sc, c, "fault_free_gains", "acting", progress=_refuse_tuning))
                  for c in paper.CONTROLLERS)
    plot = PlotTask("surveillance", "fault_free_gains", "acting", gains, str(tmp_path), rows=True,
                    point=(1.0, paper.RATE_BOUND))
    carried = plot()
    apart = [RowTask(sc, c, g, "acting") for c, g in gains] + [PointTask(sc, c, g, "acting", 1.0, paper.RATE_BOUND)
                                                                for c, g in gains]
    assert set(carried.others) == {t.key() for t in apart} == set(plot.carries())
    assert all(_same(carried.others[t.key()], t()) for t in apart)
    assert [p.name for p in carried.result[0]] == [f"surveillance_fault_free_gains_{k}.png"
                                                   for k in ("positions", "attitude", "inputs", "path3d")]


SHARED_KERNELS = {"quadwire.mixing": ("rotor_speeds", "rotor_speeds_squared"),
                  "autopilot.control.inner_loop": ("acting_torques", "control_law", "missed_steps"),
                  "autopilot.control.ekf_lqr": ("_omega_d",)}
"""Kernels the plant, the LMI's and the EKF-LQR's inner steps call (`paper_pool._PARTS`)."""


@pytest.mark.slow
def test_a_fresh_clone_compiles_each_shared_kernel_once(tmp_path):
    """The paper's parts compiled into an empty numba cache: the kernels the two inner loops
    and the plant share have one signature each (the EKF-LQR's record fields passed as arrays,
    not NestedArrays: each of those was a second compilation, ~2-3 s CPU on a fresh clone)."""
    import json
    import subprocess
    import sys
    code = ("import json, importlib; from gcs_tools import paper_pool as p; p._compile_plant(); "
            "p._compile_ekf_update(); p._compile_inner('ekf_lqr'); p._compile_inner('lmi'); "
            f"print(json.dumps({{f'{{m}}.{{n}}': len(getattr(importlib.import_module(m), n).signatures) "
            f"for m, ns in {SHARED_KERNELS!r}.items() for n in ns}}))")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env).stdout
    counts = json.loads(out.strip().splitlines()[-1])
    assert counts == {f"{m}.{n}": 1 for m, ns in SHARED_KERNELS.items() for n in ns}
