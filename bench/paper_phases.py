"""`gcs paper` with a record of where each process's CPU time went (for `paper_fresh_clone.py --phases`).

    QP_PAPER_TRACE=FILE python bench/paper_phases.py paper --json ...     (PYTHONPATH: the tree measured)

Runs `gcs_tools.cli` as `gcs` does, and appends one JSON line to FILE per task a process of
`gcs_tools.paper_pool` ran (kind, CPU seconds, wall start and end), per numba compilation
(the function, its CPU seconds with what it compiled inside it) and, for the report's process,
its CPU time when it started the pool (the imports before the fork) and at its end. The worker
processes are forked from it and inherit the record (`paper_pool._call` is looked up there by
name). `phases` sums a file into CPU seconds per process and phase.
"""
from __future__ import annotations

import atexit
import collections
import contextlib
import json
import os
import sys
import time

_TRACE = os.environ.get("QP_PAPER_TRACE", "")
_T0 = time.time()


def _log(record: dict) -> None:
    with open(_TRACE, "a") as f:
        f.write(json.dumps(record) + "\n")


def _install() -> None:
    from numba.core import event

    import gcs_tools.paper_pool as pool

    class Compiles(event.Listener):
        """numba's compilations, each with the CPU time of those it started inside it."""

        def __init__(self):
            self.open = []

        def on_start(self, ev):
            self.open.append((time.process_time(), time.time(), ev.data["dispatcher"].py_func.__qualname__))

        def on_end(self, ev):
            c0, w0, name = self.open.pop()
            if not self.open:  # only the outermost: its CPU holds the nested ones
                _log({"pid": os.getpid(), "kind": "compile", "what": name, "cpu": time.process_time() - c0,
                      "w0": w0 - _T0, "w1": time.time() - _T0})

    event.register("numba:compile", Compiles())
    call = pool._call

    def _call(task):
        c0, w0 = time.process_time(), time.time()
        result = call(task)
        _log({"pid": os.getpid(), "kind": type(task).__name__, "cpu": time.process_time() - c0,
              "w0": w0 - _T0, "w1": time.time() - _T0})
        return result

    _call.__module__, _call.__qualname__ = pool.__name__, "_call"  # pickled by that name (the pool's)
    pool._call = _call
    run_here, warm_up = pool.FlightPool.run_here, pool.FlightPool.warm_up

    def run_here_logged(self, tasks):
        c0, w0 = time.process_time(), time.time()
        run_here(self, tasks)
        _log({"pid": os.getpid(), "kind": "figures", "cpu": time.process_time() - c0, "w0": w0 - _T0,
              "w1": time.time() - _T0})

    def warm_up_logged(self, *args, **kwargs):
        _log({"pid": os.getpid(), "kind": "before_pool", "cpu": time.process_time(), "w1": time.time() - _T0})
        return warm_up(self, *args, **kwargs)

    pool.FlightPool.run_here, pool.FlightPool.warm_up = run_here_logged, warm_up_logged
    flock = pool._flock

    @contextlib.contextmanager
    def flock_logged(name):
        w0 = time.time()
        with flock(name):
            _log({"pid": os.getpid(), "kind": "lock_wait", "what": name, "wall": time.time() - w0})
            yield

    pool._flock = flock_logged
    parent = os.getpid()

    def at_exit():
        if os.getpid() == parent:
            t = os.times()
            _log({"pid": parent, "kind": "parent_total", "cpu": t.user + t.system, "w1": time.time() - _T0})

    atexit.register(at_exit)


KINDS = {"RowTask": "flights", "PointTask": "flights", "PlotTask": "plots", "FigureTask": "figures",
         "CompileTask": "compile_task", "figures": "figures"}


def phases(path) -> dict:
    """{"parent": {phase: CPU s}, "workers": [{phase: CPU s}, ...]} of a trace file: numba's
    compilation apart from the task it happened in, "flights" (Table 3 rows, sweep points),
    "plots" (the flight plots with their two flights), "figures", "compile_task" (the rest of
    the compile tasks: scenarios and inner loops built, numba's cache loaded); for the report's
    process also "before_pool" (imports before the workers start) and "rest"; for a worker also
    "lock_wait_wall": the wall seconds it waited for numba's compilation locks (`kernels_ready`)."""
    records = [json.loads(line) for line in open(path)]
    parent = next((r["pid"] for r in records if r["kind"] == "parent_total"), None)
    compiles = [r for r in records if r["kind"] == "compile"]
    by_pid: dict = collections.defaultdict(lambda: collections.defaultdict(float))
    for r in records:
        kind = KINDS.get(r["kind"])
        if kind is None:
            continue
        inside = sum(c["cpu"] for c in compiles if c["pid"] == r["pid"] and r["w0"] <= c["w0"] and c["w1"] <= r["w1"])
        by_pid[r["pid"]][kind] += r["cpu"] - inside
    for c in compiles:
        by_pid[c["pid"]]["compile"] += c["cpu"]
    out = {"parent": {}, "workers": []}
    for r in records:
        if r["kind"] == "before_pool":
            out["parent"]["before_pool"] = r["cpu"]
        if r["kind"] == "parent_total":
            out["parent"]["total"] = r["cpu"]
    p = by_pid.pop(parent, {})
    out["parent"].update(p)
    if "total" in out["parent"]:
        out["parent"]["rest"] = out["parent"]["total"] - out["parent"].get("before_pool", 0.0) - sum(p.values())
    for r in records:
        if r["kind"] == "lock_wait" and r["pid"] in by_pid:
            by_pid[r["pid"]]["lock_wait_wall"] += r["wall"]
    out["workers"] = [dict(v) for _, v in sorted(by_pid.items())]
    return out


if __name__ == "__main__":
    if not _TRACE:
        raise SystemExit("QP_PAPER_TRACE is not set")
    os.environ.setdefault("NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING", "1")  # as gcs_tools.cli.main, before numba
    _install()
    from gcs_tools import cli
    sys.argv = ["gcs", *sys.argv[1:]]
    sys.exit(cli.main())
