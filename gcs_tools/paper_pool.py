"""`gcs paper`'s independent flights in parallel processes (issue 23).

`gcs paper` flies about 250 flights of 65 s whose gains are all known before the first one
takes off (from the tuned-gain cache, or tuned first). `FlightPool.run` flies a list of them
(`RowTask`, `PointTask`, `PlotTask`) in `jobs` local processes or on a Dask cluster
(`scheduler`, as `gcs scenario run --scheduler` does) and keeps the results by what was flown;
the report then asks for each flight in its own order (`row`, `point`) and gets the kept result
(`FlightPool.start`: waiting for it while it still flies, the report assembled meanwhile), or
flies it there and then if it was not in the list. The figures drawn from the report's results
(`FigureTask`) are drawn in the report's process as their results come in (`run_here`: one
process builds matplotlib's mathtext parser for their symlog axes). On a fresh clone the local processes start
before the flights are known and compile numba's kernels in parts, each part once, side by side
(`FlightPool.warm_up`, `CompileTask`, `kernels_ready`); the others load it from numba's cache.
Every flight is deterministic (seeded
noise, no clock), so a result from another process is the same to the bit as one flown here;
only the small results travel (a Table 3 row, a sweep point, the paths of written plots), never
a 25 MB log.
"""
from __future__ import annotations

import contextlib
import functools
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
except ImportError:  # not POSIX: no lock (`_flock`)
    fcntl = None

_READY: set = set()
"""What this process has compiled (or loaded from numba's cache): the parts of `_PARTS`
("cascade", "plant", "ekf_inner") and the controllers whose fused loop is ready ("lmi",
"ekf_lqr")."""

_PARTS = {"lmi": ("ekf_update", "cascade", "plant"), "ekf_lqr": ("plant", "ekf_update", "ekf_inner", "cascade")}
"""The parts of numba's compilation a controller's fused loop is built from, in the order its
first process compiles them: "cascade" (the outer loops and the LMI's inner step), "plant"
(the plant's step and measurement), "ekf_inner" (the EKF-LQR's inner step), "ekf_update" (the
EKF's update alone: a part of "ekf_inner" the first LMI process compiles first, so that the
EKF-LQR's longer chain is shared out; the LMI process needs none of it itself)."""


@contextlib.contextmanager
def kernels_ready(*controllers: str):
    """Hold, for the first flight of each controller in this process, the locks that make the
    processes of this checkout split numba's compilation on a fresh clone, each part compiled
    once and loaded from numba's cache by the others (~0.1 s) instead of compiled again.

    The parts (`_PARTS`), one lock each, in CPU seconds compiled alone (load 1-4): "cascade"
    3.6-4.1 s, "plant" 2.1 s (its measurement and `sitl.plant.still_air_step`), "ekf_inner"
    4.3 s, of which 0.8 s are the kernels it shares with the other two (the mixing, the control
    law (7), the acting torques), 1.5 s of it the EKF's update ("ekf_update"); each fused loop
    1.1-1.2 s. The first LMI process compiles the EKF's update and the cascade while the first
    EKF-LQR process compiles the plant (whose mixing the cascade then loads), the LMI process
    loads the plant and compiles its fused loop (~7 s, then it flies), the EKF-LQR process
    loads the update, compiles the rest of its inner step (loading what the cascade shares with
    it), loads the cascade and compiles its fused loop (~7 s): nothing compiled twice, neither
    process waiting (before "ekf_update" the LMI process, ready at ~5 s, waited at its first
    plot for the EKF-LQR's loop, ready at ~9 s, once its LMI flights were flown). Locks are
    taken in the order "ekf_lqr" < "lmi" < the parts, and a part's lock is held only while
    compiling it: no deadlock. Then the caller's flight compiles the fused loop from the parts."""
    todo = [c for c in controllers if c not in _READY]
    with contextlib.ExitStack() as stack:
        for c in sorted(todo):  # one order for every process ("ekf_lqr" < "lmi")
            stack.enter_context(_flock(c))
            for part in _PARTS[c]:
                _part_ready(part)
        yield
    _READY.update(todo)


def _part_ready(part: str) -> None:
    """Compile (or load) one part of `_PARTS` under its lock."""
    if part in _READY:
        return
    with _flock(part):
        if part == "plant":
            _compile_plant()
        elif part == "ekf_update":
            _compile_ekf_update()
        else:
            _compile_inner("lmi" if part == "cascade" else "ekf_lqr")
    _READY.add(part)


def _compile_plant() -> None:
    """Compile (or load) the plant's measurement and its step in still air (the paper's plant:
    `gcs_tools.flight_loop.STILL_AIR_KERNELS`)."""
    import numpy as np

    from autopilot.control.inner_loop import missed_steps
    from gcs_tools.paper_flights import load_scenario
    from sitl.plant import still_air_step
    # the one kernel both inner steps call, compiled first here: else both processes compile it
    # side by side ("cascade" and "ekf_inner" reach it at about the same time)
    missed_steps(0.0, 0.0, 1e-3)
    plant = load_scenario("surveillance").plant(seed=0)
    sample = plant.new_sample()
    plant.measure(sample)
    still_air_step(plant.memory, np.zeros(4), 0)


def _compile_ekf_update() -> None:
    """Compile (or load) the EKF-LQR's measurement update with the argument types its inner
    step calls it with (`autopilot.control.ekf_lqr._ekf_update`, on a throwaway filter)."""
    import numpy as np

    from autopilot.control.ekf_lqr import _ekf_update
    from gcs_tools.paper_flights import load_scenario
    from quadwire.signals import SENSOR_FIELDS
    _, (buf, cst) = load_scenario("surveillance").inner_factory("ekf_lqr")().cascade_kernel()
    _ekf_update(buf[0], cst[0], np.zeros(len(SENSOR_FIELDS)))


def _compile_inner(controller: str) -> None:
    """Compile (or load) one step of a controller's cascade with the argument types of the fused
    loop: the LMI's inner step and outer loops (`FlightController.step`), the EKF-LQR's inner
    step alone (its outer loops are the LMI's)."""
    import numpy as np

    from gcs_tools.paper_flights import load_scenario
    from quadwire.signals import SENSOR_FIELDS
    fc = load_scenario("surveillance").flight_controller(controller)
    if controller == "ekf_lqr":
        step, args = fc.inner.cascade_kernel()
        step(np.zeros(len(SENSOR_FIELDS)), fc.setpoints, fc.command, *args)
    else:
        fc.step(np.zeros(len(SENSOR_FIELDS)))


@contextlib.contextmanager
def _flock(controller: str):
    if fcntl is None:  # not POSIX: no lock, each process compiles what it lacks
        yield
        return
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
    """What a scenario flies (trajectory, fault, noise), as text (kept for the last scenarios
    asked about: the report asks ~2 times a flight, and the text costs ~1 ms)."""
    kept = _SCENARIO_KEYS.get(id(scenario))
    if kept is not None and kept[0] is scenario:
        return kept[1]
    key = json.dumps(asdict(scenario), sort_keys=True, default=str)
    _SCENARIO_KEYS[id(scenario)] = (scenario, key)  # the scenario kept alive: its id stays its own
    while len(_SCENARIO_KEYS) > 64:
        del _SCENARIO_KEYS[next(iter(_SCENARIO_KEYS))]
    return key


_SCENARIO_KEYS: dict = {}


@dataclass(frozen=True)
class RowTask:
    """One flight measured as a Table 3 row (`gcs_tools.paper.fly`)."""

    scenario: object
    controller: str
    gains: OuterGains
    omega_d_source: str
    with_fault: bool = True

    def key(self) -> tuple:
        return self._key

    @functools.cached_property
    def _key(self) -> tuple:  # (asked for ~4 times a flight; the scenario's text costs ~1 ms)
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
    row: bool = False
    """Also measure the flight as a Table 3 row (`row_task`), so that it is flown once for both
    (`carries`): at scale 1 the row of the full fault, at scale 0 the row without the fault (the
    fault scaled by 0 adds 0.0 to the wrench from t_on on: that row's flight to the bit, tested).
    Other scales have no row. Not in the key."""

    def key(self) -> tuple:
        return self._key

    @functools.cached_property
    def _key(self) -> tuple:
        return ("point", scenario_key(self.scenario), self.controller, self.gains.as_tuple(), self.omega_d_source,
                float(self.scale), float(self.rate_bound))

    def row_task(self) -> RowTask:
        return RowTask(self.scenario, self.controller, self.gains, self.omega_d_source, with_fault=self.scale != 0.0)

    def carries(self) -> tuple:
        """Keys of the other tasks whose results this one returns too (see `Carried`)."""
        return (self.row_task().key(),) if self.row else ()

    def __call__(self):
        from gcs_tools.sweep import point_of_flight, sweep_point
        t0 = time.perf_counter()
        factory = self.scenario.inner_factory(self.controller, self.omega_d_source)
        with kernels_ready(self.controller):
            if not self.row:
                point = sweep_point(self.scenario, self.controller, self.gains, self.scale, self.rate_bound,
                                    inner_factory=factory, omega_d_source=self.omega_d_source)
                return point, time.perf_counter() - t0
            if self.scale not in (0.0, 1.0):
                raise ValueError(f"a sweep point carries the row of no or the full fault only (scale {self.scale})")
            from gcs_tools.paper import fly
            row, log = fly(self.scenario, self.controller, self.gains, self.omega_d_source, self.scale == 1.0)
            point = point_of_flight(self.scenario, self.scale, self.rate_bound, log)
        seconds = time.perf_counter() - t0
        return Carried((point, seconds), {self.row_task().key(): (row, seconds)})


@dataclass(frozen=True)
class Carried:
    """A task's result with the results of other tasks measured from the same flight, by key."""

    result: object
    others: dict


@dataclass(frozen=True)
class PlotTask:
    """The four flight plots of one scenario and gain set with the fault, both controllers
    (`gcs_tools.paper.plot_flights`: flown again where they are drawn, not shipped)."""

    name: str
    gain_set: str
    omega_d_source: str
    gains: tuple  # ((controller, OuterGains), ...)
    out_dir: str
    rows: bool = False
    """Also measure its flights as their Table 3 rows (`carries`: those rows' flights to the bit).
    Not in the key, as `point`."""
    point: tuple = ()
    """(1.0, rate bound): also measure them as the full fault's sweep points; () not."""

    def key(self) -> tuple:
        return ("plot", self.name, self.gain_set, self.omega_d_source, self.gains, self.out_dir)

    def carried(self) -> list:
        """The tasks whose results this one returns too (`Carried`)."""
        if self.point and self.point[0] != 1.0:
            raise ValueError(f"a plot's flights are the full fault's sweep points only (scale {self.point[0]})")
        from gcs_tools.paper_flights import load_scenario
        scenario = load_scenario(self.name)
        rows = [RowTask(scenario, c, g, self.omega_d_source) for c, g in self.gains if self.rows]
        points = [PointTask(scenario, c, g, self.omega_d_source, *self.point) for c, g in self.gains if self.point]
        return rows + points

    def carries(self) -> tuple:
        return tuple(t.key() for t in self.carried())

    def __call__(self):
        from gcs_tools.paper import plot_flights, row_of_flight
        from gcs_tools.sweep import point_of_flight
        t0 = time.perf_counter()
        carried, logs = self.carried(), {}
        with kernels_ready(*(c for c, _ in self.gains)):
            paths = plot_flights(self.name, self.gain_set, self.omega_d_source, dict(self.gains), Path(self.out_dir),
                                 logs)
        seconds = time.perf_counter() - t0
        if not carried:
            return paths, seconds
        others = {t.key(): (row_of_flight(t.scenario, logs[t.controller]) if isinstance(t, RowTask) else
                            point_of_flight(t.scenario, t.scale, t.rate_bound, logs[t.controller]), seconds)
                  for t in carried}
        return Carried((paths, seconds), others)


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


@dataclass(frozen=True)
class CompileTask:
    """The fused loops of `controllers` compiled (or loaded from numba's cache) with
    `kernels_ready`, by a flight of two steps each: sent to every local process first
    (`FlightPool.warm_up`), so that they compile while this process still looks up the gains."""

    controllers: tuple

    def key(self) -> tuple:
        return ("compile", self.controllers)

    def __call__(self):
        from gcs_tools.paper_flights import load_scenario
        from gcs_tools.simulate import simulate
        t0 = time.perf_counter()
        scenario = load_scenario("surveillance")
        with kernels_ready(*self.controllers):
            for c in self.controllers:
                simulate(scenario.plant(seed=0), scenario.flight_controller(c), 2)
        return None, time.perf_counter() - t0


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
        self._carried_by: dict = {}
        """Key of a task -> key of the submitted task that returns its result too (`Carried`)."""
        self._executor = None
        self._client = None
        self._warm: list = []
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
                self._keep(t.key(), t())
                if n % every == 0 or n == len(order):
                    progress(f"  flights ahead on 1 process: {n}/{len(order)} ({time.perf_counter() - t0:.1f} s)")
            return
        self.start(tasks, jobs, scheduler, progress)
        try:
            for key in list(self._futures):
                self._collect(key)
        finally:
            self.close()

    def warm_up(self, controllers: tuple, jobs: int = 1, scheduler: str | None = None) -> None:
        """Start the `jobs` local processes now and have them compile the fused loops of
        `controllers` (a `CompileTask` each, "ekf_lqr" first: see `kernels_ready`), while this
        process finds the flights' gains; `start` then sends the flights to them. Nothing for
        one process or a Dask scheduler (its workers compile at their first flights)."""
        if jobs <= 1 or scheduler or self._executor is not None:
            return
        # numba's compiler set up once here, before the fork, rather than in each process (~0.5 s)
        from numba.core.registry import cpu_target
        cpu_target.target_context.refresh()
        self._executor = ProcessPoolExecutor(max_workers=jobs, initializer=_init_worker)
        for c in sorted(controllers):
            self._warm.append(self._executor.submit(_call, CompileTask((c,))))

    def start(self, tasks: list, jobs: int = 1, scheduler: str | None = None, progress=print) -> None:
        """`run` without the waiting: the flights go to the processes (or the scheduler) and
        `get` waits for each as it is asked for, so that the report is assembled here while
        they fly; `submit` adds more, `close` ends the processes. jobs 1 and no scheduler:
        nothing is started (`get` flies each flight when asked)."""
        todo = {t.key(): t for t in tasks if t.key() not in self._done}
        if not todo or (jobs <= 1 and not scheduler):
            return
        order = sorted(todo.values(), key=_cost, reverse=True)
        order = _lmi_first(order) if self._warm else _first_one_per_controller(order)
        self._t0 = time.perf_counter()
        self._total, self._every = 0, max(1, len(order) // 10)
        self._where = f"the Dask scheduler {scheduler}" if scheduler else f"{jobs} processes"
        self._progress, self._finished, self._shown = progress, 0, 0
        if scheduler:
            from distributed import Client
            self._client = Client(scheduler, timeout="20s")
        elif self._executor is None:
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
            for other in getattr(t, "carries", tuple)():
                self._carried_by[other] = key
            self._total += 1

    def _count(self, _fut) -> None:
        self._finished += 1  # in the executor's (or the Dask client's) thread: count only

    def _keep(self, key, result) -> None:
        """Keep a task's result, and those it carries for other tasks (`Carried`)."""
        if isinstance(result, Carried):
            for other, r in result.others.items():
                self._done.setdefault(other, r)
                self._carried_by.pop(other, None)
            result = result.result
        self._done[key] = result

    def _collect(self, key) -> None:
        fut = self._futures.pop(key)
        self._keep(key, fut.result())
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
        self._carried_by.clear()
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None
        self._warm.clear()  # (a compilation that failed failed the flights too: they said why)
        if self._client is not None:
            self._client.close()
            self._client = None

    def run_here(self, tasks: list) -> None:
        """Run `tasks` in this process now, unless flown or sent already (for what this process
        can do while it waits for the flights: the figure of a mode whose flights are all in)."""
        for t in tasks:
            key = t.key()
            if key not in self._done and key not in self._futures:
                self._keep(key, t())

    def get(self, task):
        """The result of `task`: flown ahead (waited for if still flying), or flown now."""
        key = task.key()
        if key in self._carried_by and self._carried_by[key] in self._futures:
            self._collect(self._carried_by[key])  # flown as part of another task
        if key in self._futures:
            self._collect(key)
        if key not in self._done:
            self._keep(key, task())
            self.flown_here += 1
        return self._done[key]


def _lmi_first(order: list) -> list:
    """`order` by omega_d mode (the report's order): in the first mode the LMI flights first,
    then the plots, then the EKF-LQR flights (the processes compiled both loops (`warm_up`),
    the LMI's a little sooner, and a flight of the other controller waits for its compilation);
    in a later mode by kind of flight in the order they come (the last mode's sweep points before
    its Table 3, `gcs_tools.paper.paper_tasks`), LMI first in each. A mode's results are all in
    before the next mode's flights, so the report draws that mode's figures while the processes
    fly the next one's (the same order within each group as `order`)."""
    modes = list(dict.fromkeys(getattr(t, "omega_d_source", None) for t in order))
    kinds = {m: list(dict.fromkeys(type(t).__name__ for t in order if getattr(t, "omega_d_source", None) == m))
             for m in modes}

    def rank(task):
        mode = getattr(task, "omega_d_source", None)
        controller = {"lmi": 0, None: 1}.get(getattr(task, "controller", None), 2)
        kind = 0 if mode == modes[0] else kinds[mode].index(type(task).__name__)
        return modes.index(mode), kind, controller
    return sorted(order, key=rank)


def _first_one_per_controller(order: list) -> list:
    """`order` with a flight of each controller first, then the other LMI flights, then the
    rest (without a `warm_up`: a Dask cluster): on a fresh clone the first two processes compile
    the two controllers' parts side by side (`kernels_ready`), and the one done first (LMI) flies
    LMI flights until the EKF-LQR's is in numba's cache, rather than wait for it."""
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
