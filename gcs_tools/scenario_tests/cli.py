"""`gcs scenario run FILE... [--all] [--jobs N] [--junit FILE] [--scheduler ADDRESS] [--backend embedded|split]`.

Every file is validated before anything runs (a bad file: exit 2 with the field, the line and
what was expected). Runs go serially, in `--jobs` processes (default: the cores) or to a Dask
cluster (`--scheduler tcp://host:8786`); a bar (or a line a run) shows progress; at the end
the pass/fail table. A file with a ``sweep`` becomes one run per point; its results are
written to a JSON-lines file as they come (`--results`, default ``out/scenarios/<name>.jsonl``);
with ``--resume`` a run already in it (same file contents, same point) is not run again, so an
interrupted sweep resumes; the summary of a sweep is its table and a plot (``<name>_sweep.png``
beside the results). Sweeps in ``--all`` write results only with ``--results``.

Exit status: 0 every run passed, 1 a run failed, 2 usage or a bad file.
"""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from gcs_tools.scenario_tests.schema import ScenarioFileError, load_file

__all__ = ["add_subcommand", "cmd_run"]


def add_subcommand(sub) -> None:
    p = sub.add_parser("scenario", help="automated scenario tests (YAML files; see SCENARIOS.md)")
    ssub = p.add_subparsers(dest="scenario_command", required=True)
    r = ssub.add_parser("run", help="run scenario files and print a pass/fail table")
    r.add_argument("files", nargs="*", metavar="FILE",
                   help="scenario files (.yaml) or shipped scenario names (gcs scenario list)")
    r.add_argument("--all", action="store_true", help="every scenario shipped with quadpilot")
    r.add_argument("--jobs", "-j", type=int, default=None, help="parallel processes (default: the cores)")
    r.add_argument("--junit", metavar="FILE", help="write JUnit XML here")
    r.add_argument("--scheduler", metavar="ADDRESS", help="a Dask distributed scheduler (tcp://host:8786)")
    r.add_argument("--backend", choices=("embedded", "split"), default="embedded")
    r.add_argument("--results", metavar="FILE", help="JSON lines of a sweep's results (resumable)")
    r.add_argument("--log-dir", metavar="DIR",
                   help="write each run's MAVLink log (NAME.BACKEND.tlog) and the vehicle's flight log "
                   "(embedded: NAME.embedded.ulg; split: NAME.split.logs/) here")
    r.add_argument("--resume", action="store_true",
                   help="keep the runs already in --results (same file, same point) and run only the rest")
    r.add_argument("--no-sweep", action="store_true", help="fly a sweep file once, with its own values")
    r.add_argument("--json", action="store_true", help="print the results as JSON instead of the table")
    r.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)
    v = ssub.add_parser("check", help="validate scenario files (nothing runs)")
    v.add_argument("files", nargs="+", metavar="FILE")
    v.set_defaults(func=cmd_check)
    ls = ssub.add_parser("list", help="the shipped scenarios")
    ls.set_defaults(func=cmd_list)


def cmd_check(args) -> int:
    bad = 0
    for f in args.files:
        try:
            sc = load_file(f)
            print(f"{f}: ok ({sc.name})")
        except ScenarioFileError as e:
            bad += 1
            print(e, file=sys.stderr)
        except OSError as e:
            bad += 1
            print(f"{f}: {e}", file=sys.stderr)
    return 2 if bad else 0


def cmd_list(args) -> int:
    from gcs_tools.scenario_tests.runner import shipped_files
    for f in shipped_files():
        sc = load_file(f)
        print(f"{f.stem:28s} {sc.description.splitlines()[0] if sc.description else ''}")
    return 0


def _scenario_path(arg: str, shipped) -> Path:
    """A FILE argument: a path, or the name of a shipped scenario as `gcs scenario list`
    prints it (a file of that name that exists wins)."""
    path = Path(arg)
    if path.exists() or path.suffix:
        return path
    return next((f for f in shipped if f.stem == arg), path)


def cmd_run(args) -> int:
    from gcs_tools.scenario_tests import runner
    given = [_scenario_path(f, runner.shipped_files()) for f in args.files]
    files = list(given)
    if args.all:
        files += runner.shipped_files()
    if not files:
        print("gcs scenario run: give FILE... or --all", file=sys.stderr)
        return 2
    if args.jobs is not None and args.jobs < 1:
        print(f"gcs scenario run: --jobs must be at least 1, got {args.jobs}", file=sys.stderr)
        return 2
    try:
        specs = runner.expand(files, args.backend, sweeps=not args.no_sweep)
    except ScenarioFileError as e:
        print(e, file=sys.stderr)
        print("gcs scenario run: nothing was run", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"gcs scenario run: {e}", file=sys.stderr)
        return 2
    explicit = {str(f) for f in given}
    sweep_files = {s.file for s in specs if s.point and (s.file in explicit or args.results)}
    results_path = None
    done: dict = {}
    if sweep_files:
        stem = Path(sorted(sweep_files)[0]).stem if len(sweep_files) == 1 else "sweep"
        results_path = Path(args.results or Path("out/scenarios") / f"{stem}.jsonl")
        results_path.parent.mkdir(parents=True, exist_ok=True)
        if args.resume:
            done = runner.load_results(results_path)
            # rewrite without a torn last line (an interrupted write), so appends start clean
            results_path.write_text("".join(json.dumps(r) + "\n" for r in done.values()))
        else:
            results_path.write_text("")
    todo = [s for s in specs if s.key not in done]
    jobs = args.jobs or os.cpu_count() or 1
    bar = runner.progress(len(specs), enabled=not args.quiet and not args.json)
    bar.update(len(specs) - len(todo))
    sink = open(results_path, "a") if results_path else None  # noqa: SIM115 - closed below

    def on_result(r):
        if sink and r["point"]:
            sink.write(json.dumps(r) + "\n")
            sink.flush()
        bar.update(1)
        if not args.quiet and not args.json:
            bar.write(f"{'PASS' if r['passed'] else 'FAIL'} {r['name']} ({r['backend']}, "
                      f"{r['t_end']:.1f} s simulated in {r['wall_s']:.1f} s)", file=sys.stderr)

    t0 = time.perf_counter()
    try:
        fresh = runner.run_all(todo, jobs=jobs, scheduler=args.scheduler, on_result=on_result, log_dir=args.log_dir)
    finally:
        bar.close()
        if sink:
            sink.close()
    by_key = {**done, **{r["key"]: r for r in fresh}}
    results = [by_key[s.key] for s in specs if s.key in by_key]
    wall = time.perf_counter() - t0
    if args.json:
        print(json.dumps(results, indent=1))
    else:
        print(runner.format_table(results))
        print(f"{len(fresh)} runs in {wall:.1f} s ({len(specs) - len(todo)} from {results_path})"
              if done else f"{len(fresh)} runs in {wall:.1f} s")
    if results_path:
        from gcs_tools.scenario_tests.sweep import plot_sweep
        for f in sorted(sweep_files):
            rs = [r for r in results if r["file"] == f]
            png = plot_sweep(rs, results_path.with_name(f"{Path(f).stem}_sweep.png"))
            if png and not args.json:
                print(f"sweep: {results_path} ({len(rs)} runs), plot {png}")
    if args.junit:
        runner.write_junit(results, args.junit)
    return 0 if results and all(r["passed"] for r in results) and len(results) == len(specs) else 1
