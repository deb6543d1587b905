"""Running scenario files: serial, in parallel processes, or on a Dask cluster; tables, JUnit XML,
sweeps written as JSON lines as they come.

A run is ``(file, point, backend)``: `point` is one sweep point (empty without a sweep). The
work function `run_one` is module-level and takes and returns plain data, so it pickles to a
process pool or a Dask worker alike; every run builds its own simulation from the file.
"""
from __future__ import annotations

import functools
import hashlib
import json
import os
import sys
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from gcs_tools.scenario_tests.schema import apply_sweep_point, load_file, sweep_points

__all__ = ["RunSpec", "shipped_files", "expand", "run_one", "run_all", "format_table", "write_junit",
           "run_key", "load_results"]


@dataclass(frozen=True)
class RunSpec:
    file: str
    point: tuple = ()          # sorted (axis, value) pairs
    backend: str = "embedded"

    @property
    def key(self) -> str:
        return run_key(self.file, dict(self.point), self.backend)


def run_key(file: str, point: dict, backend: str) -> str:
    """The identity of a run: the file's name and a digest of its contents, the point, the backend."""
    try:
        digest = hashlib.sha256(Path(file).read_bytes()).hexdigest()[:16]
    except OSError:
        digest = ""
    return json.dumps([Path(file).name, digest, sorted(point.items()), backend])


def shipped_files() -> list[Path]:
    """The scenarios shipped as package data (`gcs_tools/scenario_tests/scenarios/*.yaml`)."""
    root = resources.files("gcs_tools.scenario_tests") / "scenarios"
    return sorted(Path(str(p)) for p in root.iterdir() if p.name.endswith((".yaml", ".yml")))


def expand(files: Iterable[str | Path], backend: str = "embedded", sweeps: bool = True) -> list[RunSpec]:
    """Every run of the files: one per sweep point (validates every file first; a bad file
    raises `ScenarioFileError` before anything runs)."""
    specs = []
    for f in files:
        sc = load_file(f)
        points = sweep_points(sc.sweep) if sweeps else [{}]
        for p in points:
            specs.append(RunSpec(str(f), tuple(sorted(p.items())), backend))
    return specs


def run_one(spec: RunSpec, log_dir: str | None = None) -> dict:
    """Fly one run and return its `RunResult` as a dict (the work unit of pools and clusters)."""
    from gcs_tools.scenario_tests.engine import run_scenario
    path = Path(spec.file)
    sc = load_file(path)
    point = dict(spec.point)
    if point or sc.sweep is not None:
        sc = apply_sweep_point(sc, point)
    if spec.backend == "split":
        from gcs_tools.scenario_tests.split import SplitBackend as factory
    else:
        from gcs_tools.scenario_tests.embedded import EmbeddedBackend as factory
    log_path = Path(log_dir) / f"{sc.name}.{spec.backend}.tlog" if log_dir else None
    if log_path is not None:  # and the vehicle's flight log (.ulg) beside it
        factory = functools.partial(factory, ulog_path=log_path.with_suffix(".ulg"))
    res = run_scenario(sc, factory, file=str(path), base_dir=path.parent, point=point, log_path=log_path)
    out = res.to_json()
    out["key"] = spec.key
    return out


def _init_worker() -> None:
    # One thread per worker process: the 2-core budget is the processes'
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def run_all(specs: list[RunSpec], jobs: int = 1, scheduler: str | None = None,
            on_result: Callable[[dict], None] | None = None, log_dir: str | None = None) -> list[dict]:
    """Run `specs` (serially if jobs == 1, else in `jobs` processes, or on the Dask cluster at
    `scheduler`); `on_result(result)` as each run finishes. Returns results in spec order."""
    results: dict[str, dict] = {}
    if jobs > 1 or scheduler:
        specs_by_cost = sorted(specs, key=_cost, reverse=True)   # longest first: the shortest makespan
    else:
        specs_by_cost = specs

    def done(r):
        results[r["key"]] = r
        if on_result:
            on_result(r)

    if scheduler:
        from distributed import Client
        from distributed import as_completed as dask_completed
        with Client(scheduler, timeout="20s") as client:
            futures = [client.submit(run_one, s, log_dir, key=f"scenario-{i}-{time.time_ns()}", pure=False,
                                     priority=len(specs) - i) for i, s in enumerate(specs_by_cost)]
            for fut in dask_completed(futures):
                done(fut.result())
    elif jobs <= 1 or len(specs) <= 1:
        for s in specs:
            done(run_one(s, log_dir))
    else:
        with ProcessPoolExecutor(max_workers=min(jobs, len(specs)), initializer=_init_worker) as pool:
            futures = [pool.submit(run_one, s, log_dir) for s in specs_by_cost]
            for fut in as_completed(futures):
                done(fut.result())
    return [results[s.key] for s in specs if s.key in results]


def _cost(spec: RunSpec) -> float:
    """Expected cost of a run: its file's longest flight [s] (split runs cost more)."""
    try:
        d = load_file(spec.file).duration
    except Exception:
        d = 0.0
    return d


# --------------------------------------------------------------------------------------- output
def _short(r: dict) -> str:
    return r["name"]


def format_table(results: list[dict]) -> str:
    """The pass/fail table: one row a run, and under a failed one the checks that failed."""
    rows = [("scenario", "backend", "result", "t_end [s]", "wall [s]", "speed")]
    for r in results:
        speed = f"{r['t_end'] / r['wall_s']:.0f}x" if r["wall_s"] > 0 else "-"
        rows.append((_short(r), r["backend"], "PASS" if r["passed"] else "FAIL", f"{r['t_end']:.2f}",
                     f"{r['wall_s']:.2f}", speed))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = []
    for n, row in enumerate(rows):
        lines.append("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip())
        if n == 0:
            lines.append("  ".join("-" * w for w in widths))
        elif not results[n - 1]["passed"]:
            r = results[n - 1]
            if r.get("error"):
                lines.append(f"    error: {r['error']}")
            for c in r["checks"]:
                if not c["passed"]:
                    lines.append(f"    {c['name']}: {c['detail']}")
    n_pass = sum(r["passed"] for r in results)
    lines.append(f"{n_pass} of {len(results)} passed")
    return "\n".join(lines)


def write_junit(results: list[dict], path: str | Path) -> Path:
    """JUnit XML (one testsuite, one testcase a run; a failure carries the failed checks)."""
    suite = ET.Element("testsuite", name="quadpilot-scenarios", tests=str(len(results)),
                       failures=str(sum(1 for r in results if not r["passed"] and not r.get("error"))),
                       errors=str(sum(1 for r in results if r.get("error"))),
                       time=f"{sum(r['wall_s'] for r in results):.3f}")
    for r in results:
        case = ET.SubElement(suite, "testcase", classname=f"scenarios.{Path(r['file']).stem}",
                             name=f"{r['name']} [{r['backend']}]", time=f"{r['wall_s']:.3f}")
        props = ET.SubElement(case, "properties")
        for c in r["checks"]:
            for what in ("value", "limit"):
                ET.SubElement(props, "property", name=f"{c['name']}.{what}", value=_property(c.get(what)))
            ET.SubElement(props, "property", name=f"{c['name']}.passed", value=str(bool(c["passed"])).lower())
        if r.get("error"):
            ET.SubElement(case, "error", message=r["error"]).text = r["values"].get("traceback", r["error"])
        elif not r["passed"]:
            fails = [f"{c['name']}: {c['detail']}" for c in r["checks"] if not c["passed"]]
            ET.SubElement(case, "failure", message=fails[0] if fails else "failed").text = "\n".join(fails)
        ET.SubElement(case, "system-out").text = "\n".join(f"{c['name']}: {c['detail']}" for c in r["checks"])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(suite).write(path, encoding="utf-8", xml_declaration=True)
    return path


def _property(v) -> str:
    """A check's value or limit as a JUnit property: a number as it is, a list space-separated
    (braking's distance and overshoot), none as the empty string."""
    if v is None:
        return ""
    if isinstance(v, list | tuple):
        return " ".join(_property(x) for x in v)
    return f"{v:g}" if isinstance(v, float) else str(v)


def load_results(path: str | Path) -> dict[str, dict]:
    """Results already in a JSON-lines file, by key (a torn last line is ignored)."""
    out = {}
    p = Path(path)
    if not p.exists():
        return out
    for line in p.read_text().splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        if "key" in r:
            out[r["key"]] = r
    return out


def progress(total: int, enabled: bool = True):
    """A tqdm bar on stderr (a line a run when stderr is not a terminal)."""
    from tqdm import tqdm
    return tqdm(total=total, file=sys.stderr, unit="run", disable=not enabled, dynamic_ncols=True,
                mininterval=0.5)
