"""`gcs paper`'s independent flights in parallel processes (issue 23).

`gcs paper` flies about 250 flights of 65 s whose gains are all known before the first one
takes off (from the tuned-gain cache, or tuned first). `FlightPool.run` flies a list of them
(`RowTask`, `PointTask`, `PlotTask`) in `jobs` local processes or on a Dask cluster
(`scheduler`, as `gcs scenario run --scheduler` does) and keeps the results by what was flown;
the report then asks for each flight in its own order (`row`, `point`) and gets the kept result
(`FlightPool.start`: waiting for it while it still flies, the report assembled meanwhile), or
flies it there and then if it was not in the list. The figures drawn from the report's results
(`FigureTask`) go to the same processes at the end. On a fresh clone one process compiles each
fused loop while the others wait for numba's cache (`kernels_ready`). Every flight is deterministic (seeded
noise, no clock), so a result from another process is the same to the bit as one flown here;
only the small results travel (a Table 3 row, a sweep point, the paths of written plots), never
a 25 MB log.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

from autopilot.control.outer_loop import OuterGains

try:
    import fcntl
except ImportError:  # not POSIX: no lock, each process compiles what it lacks
    fcntl = None

_READY: set = set()
"""The controllers whose fused loop this process has flown (compiled or loaded from numba's cache)."""


@contextlib.contextmanager
def kernels_ready(*controllers: str):
    """Hold, for the first flight of each controller in this process, a lock per controller
    shared by every process of this checkout, so that on a fresh clone one process compiles a
    controller's fused loop (EKF-LQR ~7 s, LMI ~8 s of CPU with the plant's kernels) and writes
    it into numba's cache while the others wait for it and then load it (~0.3 s), instead of
    compiling it again each (a worker that finished the LMI compile took a plot task and
    compiled the EKF-LQR a second time)."""
    todo = [c for c in controllers if c not in _READY]
    with contextlib.ExitStack() as stack:
        if fcntl is not None:
            for c in sorted(todo):  # one order for every process ("ekf_lqr" < "lmi"): no deadlock
                stack.enter_context(_flock(c))
        if "ekf_lqr" in todo:
            # the EKF-LQR's own kernels first (~7 s), while the LMI's process compiles the plant's
            # and the cascade's with its loop (~7 s); then wait for those in the cache, so that
            # the EKF-LQR's fused loop loads them (its own compile: ~1.6 s; 12.7 s alone)
            _compile_ekf_step()
            if "lmi" not in todo and "lmi" not in _READY and fcntl is not None:
                with _flock("lmi"):
                    pass
        yield
    _READY.update(todo)


def _compile_ekf_step() -> None:
    """Compile (or load) the EKF-LQR's inner step for the fused loop's argument types."""
    import numpy as np

    from autopilot.control.ekf_lqr import EkfLqr
    from quadwire.signals import COMMAND_FIELDS, SENSOR_FIELDS, SETPOINT_FIELDS
    step, args = EkfLqr().cascade_kernel()
    step(np.zeros(len(SENSOR_FIELDS)), np.zeros(len(SETPOINT_FIELDS)), np.zeros(len(COMMAND_FIELDS)), *args)


@contextlib.contextmanager
def _flock(controller: str):
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    tag = hashlib.sha256(root.encode()).hexdigest()[:12]
    path = os.path.join(tempfile.gettempdir(), f"quadpilot-numba-{tag}-{controller}.lock")
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def scenario_key(scenario) -> str:
    """What a scenario flies (trajectory, fault, noise), as text."""
    return json.dumps(asdict(scenario), sort_keys=True, default=str)


@dataclass(frozen=True)
class RowTask:
    """One flight measured as a Table 3 row (`gcs_tools.paper.fly`)."""

    scenario: object
    controller: str
    gains: OuterGains
    omega_d_source: str
    with_fault: bool = True

    def key(self) -> tuple:
        return ("row", scenario_key(self.scenario), self.controller, self.gains.as_tuple(), self.omega_d_source,
                bool(self.with_fault))

    def __call__(self):
        from gcs_tools.paper import fly
        t0 = time.perf_counter()
        with kernels_ready(self.controller):
            row, _log = fly(self.scenario, self.controller, self.gains, self.omega_d_source, self.with_fault)
        return row, time.perf_counter() - t0


@dataclass(frozen=True)
class PointTask:
    """One flight of the fault sweep (`gcs_tools.sweep.sweep_point`)."""

    scenario: object
    controller: str
    gains: OuterGains
    omega_d_source: str
    scale: float
    rate_bound: float

    def key(self) -> tuple:
        return ("point", scenario_key(self.scenario), self.controller, self.gains.as_tuple(), self.omega_d_source,
                float(self.scale), float(self.rate_bound))

    def __call__(self):
        from gcs_tools.sweep import sweep_point
        t0 = time.perf_counter()
        factory = self.scenario.inner_factory(self.controller, self.omega_d_source)
        with kernels_ready(self.controller):
            point = sweep_point(self.scenario, self.controller, self.gains, self.scale, self.rate_bound,
                                inner_factory=factory, omega_d_source=self.omega_d_source)
        return point, time.perf_counter() - t0


@dataclass(frozen=True)
class PlotTask:
    """The four flight plots of one scenario and gain set with the fault, both controllers
    (`gcs_tools.paper.plot_flights`: flown again where they are drawn, not shipped)."""

    name: str
    gain_set: str
    omega_d_source: str
    gains: tuple  # ((controller, OuterGains), ...)
    out_dir: str

    def key(self) -> tuple:
        return ("plot", self.name, self.gain_set, self.omega_d_source, self.gains, self.out_dir)

    def __call__(self):
        from gcs_tools.paper import plot_flights
        t0 = time.perf_counter()
        with kernels_ready(*(c for c, _ in self.gains)):
            paths = plot_flights(self.name, self.gain_set, self.omega_d_source, dict(self.gains), Path(self.out_dir))
        return paths, time.perf_counter() - t0


@dataclass(frozen=True)
class FigureTask:
    """One figure of `gcs_tools.plots` drawn from a report's results (no flight): `function`
    of that module called with `args` (a path among them); returns the PNG's path."""

    function: str
    args: tuple

    def key(self) -> tuple:
        return ("figure", self.function, json.dumps(self.args, sort_keys=True, default=str))

    def __call__(self):
        from gcs_tools import plots
        t0 = time.perf_counter()
        fn = getattr(plots, self.function)
        args = [Path(a) if isinstance(a, str) and a.endswith(".png") else a for a in self.args]
        for a in args:
            if isinstance(a, Path):
                a.parent.mkdir(parents=True, exist_ok=True)
        path = fn(*args)
        return path, time.perf_counter() - t0


def _call(task):
    return task()


def _init_worker() -> None:
    # One thread per worker process: the cores are the processes'
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")


class FlightPool:
    """Results of flights flown ahead, by what was flown (see the module text)."""

    def __init__(self):
        self._done: dict = {}
        self._futures: dict = {}
        self._executor = None
        self._client = None
        self.flown_here = 0
        """Flights `get` had to fly itself (none after a `run` of `gcs_tools.paper.paper_tasks`)."""

    def __len__(self) -> int:
        return len(self._done)

    def run(self, tasks: list, jobs: int = 1, scheduler: str | None = None, progress=print) -> None:
        """Fly `tasks` (the costliest first) in `jobs` processes, or on the Dask scheduler at
        `scheduler`, and wait for them all; a line of progress at every tenth done."""
        if jobs <= 1 and not scheduler:
            order = [t for t in tasks if t.key() not in self._done]
            t0, every = time.perf_counter(), max(1, len(order) // 10)
            for n, t in enumerate(order, 1):
                self._done[t.key()] = t()
                if n % every == 0 or n == len(order):
                    progress(f"  flights ahead on 1 process: {n}/{len(order)} ({time.perf_counter() - t0:.1f} s)")
            return
        self.start(tasks, jobs, scheduler, progress)
        try:
            for key in list(self._futures):
                self._collect(key)
        finally:
            self.close()

    def start(self, tasks: list, jobs: int = 1, scheduler: str | None = None, progress=print) -> None:
        """`run` without the waiting: the flights go to the processes (or the scheduler) and
        `get` waits for each as it is asked for, so that the report is assembled here while
        they fly; `submit` adds more, `close` ends the processes. jobs 1 and no scheduler:
        nothing is started (`get` flies each flight when asked)."""
        todo = {t.key(): t for t in tasks if t.key() not in self._done}
        if not todo or (jobs <= 1 and not scheduler):
            return
        order = _first_one_per_controller(sorted(todo.values(), key=_cost, reverse=True))
        self._t0 = time.perf_counter()
        self._total, self._every = 0, max(1, len(order) // 10)
        self._where = f"the Dask scheduler {scheduler}" if scheduler else f"{jobs} processes"
        self._progress, self._finished, self._shown = progress, 0, 0
        if scheduler:
            from distributed import Client
            self._client = Client(scheduler, timeout="20s")
        else:
            self._executor = ProcessPoolExecutor(max_workers=min(jobs, len(order)), initializer=_init_worker)
        self.submit(order)

    def submit(self, tasks: list) -> None:
        """More tasks to the running processes (after `start`; else nothing: `get` runs them)."""
        for t in tasks:
            key = t.key()
            if key in self._done or key in self._futures:
                continue
            if self._client is not None:
                fut = self._client.submit(_call, t, key=f"paper-{len(self._futures)}-{time.time_ns()}", pure=False,
                                          priority=-len(self._futures))
            elif self._executor is not None:
                fut = self._executor.submit(_call, t)
            else:
                return
            fut.add_done_callback(self._count)
            self._futures[key] = fut
            self._total += 1

    def _count(self, _fut) -> None:
        self._finished += 1  # in the executor's (or the Dask client's) thread: count only

    def _collect(self, key) -> None:
        fut = self._futures.pop(key)
        self._done[key] = fut.result()
        # a line of progress (from this thread) at every tenth done
        n = self._finished if self._futures else self._total
        if n // self._every > self._shown // self._every or (n == self._total and self._shown < n):
            self._shown = n
            self._progress(f"  flights ahead on {self._where}: {n}/{self._total} "
                           f"({time.perf_counter() - self._t0:.1f} s)")

    def close(self) -> None:
        """End the processes (or the scheduler's client); flights not asked for yet are dropped
        (the report asked for all it needs; after an error or Ctrl-C nothing waits for them)."""
        for fut in self._futures.values():
            fut.cancel()
        self._futures.clear()
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None
        if self._client is not None:
            self._client.close()
            self._client = None

    def get(self, task):
        """The result of `task`: flown ahead (waited for if still flying), or flown now."""
        key = task.key()
        if key in self._futures:
            self._collect(key)
        if key not in self._done:
            self._done[key] = task()
            self.flown_here += 1
        return self._done[key]


def _first_one_per_controller(order: list) -> list:
    """`order` with a flight of each controller first, then the other LMI flights, then the
    rest: on a fresh clone the two processes compile the two fused loops side by side
    (`kernels_ready`), and the one done first (LMI) flies LMI flights until the EKF-LQR's is in
    numba's cache, rather than wait for it."""
    firsts = []
    for controller in ("ekf_lqr", "lmi"):
        task = next((t for t in order if getattr(t, "controller", None) == controller), None)
        if task is not None:
            firsts.append(task)
    rest = [t for t in order if all(t is not f for f in firsts)]
    lmi = [t for t in rest if getattr(t, "controller", None) == "lmi"]
    return firsts + lmi + [t for t in rest if getattr(t, "controller", None) != "lmi"]


def _cost(task) -> float:
    """Relative cost: plots most, then EKF-LQR flights (about twice an LMI flight's)."""
    if isinstance(task, (PlotTask, FigureTask)):
        return 10.0
    return 2.0 if task.controller == "ekf_lqr" else 1.0
