"""The named compiled state (issue 23 item 1) against a commit's flat offsets: same numbers, same speed.

    python bench/named_state.py --against-rev ef6723a     # the commit before the records
    python bench/named_state.py --against-rev ef6723a --rounds 9

    python bench/named_state.py --against-rev 858f9e3 --only ekf_lqr   # the EKF-LQR's records alone

For the attitude filter (`autopilot.estimation.attitude_filter`), the sensor model
(`sitl.sensors`), the environment with the plant (`sitl.environment`, `sitl.plant`), the
navigation EKF's configuration (`autopilot.estimation.ekf`) and the EKF-LQR's buffer and
constants (`autopilot.control.ekf_lqr`, `ekf_predictor`, with `autopilot.control.flight_controller`), that
commit's module (`git show REV:path`, loaded under another name in this process) and this tree's
run the same inputs:

1. bit for bit: the attitude filter's estimates over 200,000 steps; the raw sensors of every
   unit x failure (and the satellites 10 -> 3 -> 9) over 30,000 steps each; the air
   (`sample_air`) and 20,000 plant steps of four environments, with the plant's memory bytes;
   the EKF's arrays over 20,000 steps of the plant's sensors (healthy; from half way GNSS WRONG,
   accelerometer GARBAGE, gyro GARBAGE, gyro OFF, GNSS OFF: the noisy IMU's, the coasting's and the
   fake position's paths);
   the EKF-LQR's torques, buffer and constants over 20,000 steps with 4 stalls (the paper's
   loop, "acting" omega_d with rotor limits, QP_TUNING 3's delay line), and
   `FlightController.step`'s command on QP_TUNING 3's;
2. the kernel's cost in a compiled loop (no dispatch: numba calls the kernel passed in), and
   the Python-facing call where the project calls it from Python (the EKF's window through
   its bound entry point, as `NavigationEkf`; `EkfLqr.step`; `FlightController.step`, the
   split vehicle's Python cascade), in alternating rounds (the host's swings hit
   both alike): the best of each, and this tree / that commit.

Printed: one line per check, one per kernel "old ... ns, new ... ns, new/old ...".
"""
from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

HERE = Path(__file__).resolve().parents[1]
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))


def _load(rev: str, path: str, name: str, tmp: Path, replace: dict | None = None):
    """Module `path` of commit `rev` as module `name` (other modules it imports as listed in
    `replace`: {module name: module}, only while it is executed)."""
    src = subprocess.run(["git", "-C", str(HERE), "show", f"{rev}:{path}"], check=True,
                         capture_output=True, text=True).stdout
    file = tmp / f"{name}.py"
    file.write_text(src)
    spec = importlib.util.spec_from_file_location(name, file)
    mod = importlib.util.module_from_spec(spec)
    mod.__rev__, mod.__tmp__ = rev, tmp
    saved = {k: sys.modules.get(k) for k in (replace or {})}
    # `from package import module` reads the package's attribute: swapped too
    parents = [(sys.modules.get(k.rpartition(".")[0]), k.rpartition(".")[2]) for k in (replace or {})]
    attrs = [getattr(p, a, None) if p is not None else None for p, a in parents]
    sys.modules.update(replace or {})
    for (p, a), m in zip(parents, (replace or {}).values(), strict=True):
        if p is not None:
            setattr(p, a, m)
    sys.modules[name] = mod
    try:
        spec.loader.exec_module(mod)
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v
        for (p, a), v in zip(parents, attrs, strict=True):
            if p is not None and v is not None:
                setattr(p, a, v)
    return mod


def _best_ratio(label: str, old_fn, new_fn, rounds: int, per: int) -> None:
    a, b = [], []
    for _ in range(rounds):
        a.append(old_fn())
        b.append(new_fn())
    ta, tb = min(a) / per, min(b) / per
    print(f"{label}: old {ta * 1e9:.0f} ns, new {tb * 1e9:.0f} ns, new/old {tb / ta:.3f}")


@numba.njit
def _drive_filter(fn, mem, out, raws, reps):
    for _ in range(reps):
        for k in range(out.shape[0]):
            fn(mem, out[k], raws[k])


def attitude_filter(old, rounds: int) -> None:
    from autopilot.estimation import attitude_filter as new
    from quadwire.signals import R_VALID, RAW_SENSOR_FIELDS, SENSOR_FIELDS, VALID_GYRO
    n = 200_000
    rng = np.random.default_rng(1)
    samples = rng.normal(0, 0.01, (n, len(SENSOR_FIELDS)))
    raws = rng.normal(0, 0.1, (n, len(RAW_SENSOR_FIELDS)))
    raws[:, R_VALID] = VALID_GYRO
    raws[5000:5100, R_VALID] = 0  # a gyro outage: the filter restarts

    def run(mod, reps=1):
        f = mod.AttitudeFilter(0.3, 1e-3)
        out = samples.copy()
        _drive_filter(mod.attitude_filter_step, f.memory, out[:10].copy(), raws[:10], 1)
        t = time.perf_counter()
        _drive_filter(mod.attitude_filter_step, f.memory, out, raws, reps)
        return time.perf_counter() - t, out

    assert run(old)[1].tobytes() == run(new)[1].tobytes(), "attitude filter: not bit-identical"
    split = []
    for mod in (old, new):
        f = mod.AttitudeFilter(0.3, 1e-3)
        out = samples[:20_000].copy()
        for k in range(out.shape[0]):
            f.step_after(out[k], raws[k - 1], k > 0)
        split.append(out.tobytes())
    assert split[0] == split[1], "attitude filter (step_after): not bit-identical"
    print(f"attitude filter: {n} steps (and 20,000 of step_after) bit-identical")
    _best_ratio("attitude_filter_step, compiled loop", lambda: run(old, 3)[0], lambda: run(new, 3)[0], rounds, 3 * n)


@numba.njit
def _drive_sensors(fn, mem, out, noise, states, reps):
    for r in range(reps):
        for k in range(states.shape[0]):
            fn(mem, out, noise, k % noise.shape[0], states[k], r * states.shape[0] + k)


def sensors(old, rounds: int) -> None:
    from quadwire.wire import SensorFailure, SensorUnit
    from sitl import sensors as new
    n = 30_000
    rng = np.random.default_rng(3)
    states = np.cumsum(rng.normal(0, 1e-3, (n, 12)), axis=0)

    def flight(mod, unit, failure, k_on=4000):
        sm = mod.SensorModel(mod.SensorConfig(), seed=7)
        rows = np.empty((n, len(sm.raw)))
        for k in range(n):
            if k == k_on:
                sm.inject(unit, failure, k)
            if k in (2 * k_on, 3 * k_on):
                sm.set_satellites(3 if k == 2 * k_on else 9)
            rows[k] = sm.update(states[k], k)
        return rows.tobytes()

    count = 0
    for unit in SensorUnit:
        for failure in SensorFailure:
            if failure == SensorFailure.DELAYED and unit != SensorUnit.GPS:
                continue
            assert flight(old, unit, failure) == flight(new, unit, failure), (unit.name, failure.name)
            count += 1
    print(f"sensors: {count} flights of {n} steps (every unit x failure, satellites 10 -> 3 -> 9) bit-identical")
    noise = rng.standard_normal((1024, new.N_NOISE))

    def kernel(mod):
        sm = mod.SensorModel(mod.SensorConfig(), seed=7)
        _drive_sensors(mod.sensor_step, sm.memory, sm.raw, noise, states[:10], 1)
        t = time.perf_counter()
        _drive_sensors(mod.sensor_step, sm.memory, sm.raw, noise, states, 5)
        return time.perf_counter() - t

    def update(mod):
        sm = mod.SensorModel(mod.SensorConfig(), seed=7)
        sm.update(states[0], 0)
        t = time.perf_counter()
        for k in range(1, n):
            sm.update(states[k], k)
        return time.perf_counter() - t

    _best_ratio("sensor_step, compiled loop", lambda: kernel(old), lambda: kernel(new), rounds, 5 * n)
    _best_ratio("SensorModel.update", lambda: update(old), lambda: update(new), rounds, n - 1)


@numba.njit
def _drive_plant(step, memory, cmds, reps):
    for r in range(reps):
        for k in range(cmds.shape[0]):
            step(memory, cmds[k], r * cmds.shape[0] + k)


def environment(old_env, old_plant, rounds: int) -> None:
    from quadwire.plant_config import Environment, Gust, vehicle_config
    from sitl import environment as new_env
    from sitl import plant as new_plant
    gusts = (Gust(t_on=1.0, duration=2.0, speed=6.0, dir_deg=180.0, up=-1.0),
             Gust(t_on=2.5, duration=1.0, speed=3.0, dir_deg=40.0))
    envs = {"wind, turbulence, gusts": Environment(wind_speed=5.0, wind_dir_deg=30.0, turbulence=8.0, gusts=gusts),
            "turbulence": Environment(turbulence=12.0), "gusts": Environment(gusts=gusts, drag_linear=0.0),
            "still air": Environment()}
    n = 20_000

    def env_memory(model):
        return model.memory if hasattr(model, "memory") else model.vector

    for name, env in envs.items():
        air = [mod.sample_air(env_memory(mod.EnvironmentModel(env, 1.0, 1e-3, 3)), 0, n, 1e-3, np.zeros((n, 3)))
               for mod in (old_env, new_env)]
        assert air[0].tobytes() == air[1].tobytes(), name
        cfg = vehicle_config(environment=env)
        plants = old_plant.Plant(config=cfg, seed=5), new_plant.Plant(config=cfg, seed=5)
        cmds = np.array([plants[0].params.m * plants[0].params.g, 0, 0, 0]) \
            + np.random.default_rng(0).normal(0, 0.05, (n, 4))
        for k in range(n):
            for p in plants:
                p.step(cmds[k])
        same_bytes = plants[0].memory.tobytes() == plants[1].memory.tobytes()
        assert np.array_equal(plants[0].state.view(np.uint64), plants[1].state.view(np.uint64)), name
        print(f"environment, {name}: sample_air and {n} plant steps bit-identical"
              f"{' (the plant memory bytes too)' if same_bytes else ''}")
    cfg = vehicle_config(environment=envs["wind, turbulence, gusts"])
    params = new_plant.Plant(config=cfg).params
    hover = np.tile([params.m * params.g, 0.0, 0.0, 0.0], (n, 1))

    def plant_kernel(mod):
        p = mod.Plant(config=cfg, seed=5)
        p.state[2] = 100.0
        _drive_plant(mod._plant_step, p.memory, hover[:10], 1)
        t = time.perf_counter()
        _drive_plant(mod._plant_step, p.memory, hover, 5)
        return time.perf_counter() - t

    def air(mod):
        v = env_memory(mod.EnvironmentModel(envs["wind, turbulence, gusts"], 1.0, 1e-3, 3))
        out = np.zeros((n, 3))
        mod.sample_air(v, 0, 10, 1e-3, out)
        t = time.perf_counter()
        for r in range(5):
            mod.sample_air(v, r * n, n, 1e-3, out)
        return time.perf_counter() - t

    _best_ratio("_plant_step in wind, turbulence, gusts, compiled loop", lambda: plant_kernel(old_plant),
                lambda: plant_kernel(new_plant), rounds, 5 * n)
    _best_ratio("sample_air", lambda: air(old_env), lambda: air(new_env), rounds, 5 * n)


def navigation_ekf(old, rounds: int) -> None:
    from autopilot.estimation import ekf as new
    from autopilot.estimation.estimator import EkfConfig
    from quadwire.compiled import bound
    from quadwire.wire import SensorFailure, SensorUnit
    from sitl.sensors import SensorConfig, SensorModel
    n = 20_000
    rng = np.random.default_rng(5)
    states = np.zeros((n, 12))
    states[:, 3:6] = np.cumsum(rng.normal(0, 2e-4, (n, 3)), axis=0)   # a slow random walk in velocity
    states[:, 0:3] = np.cumsum(states[:, 3:6], axis=0) * 1e-3
    states[:, 2] += 5.0
    failures = ((SensorUnit.BARO, SensorFailure.OK), (SensorUnit.GPS, SensorFailure.WRONG),
                (SensorUnit.ACCEL, SensorFailure.GARBAGE), (SensorUnit.GYRO, SensorFailure.GARBAGE),
                (SensorUnit.GYRO, SensorFailure.OFF), (SensorUnit.GPS, SensorFailure.OFF))
    streams = []
    for unit, failure in failures:   # healthy; each failure from half way
        sm = SensorModel(SensorConfig(), seed=2)
        rows = []
        for k in range(n):
            if k == n // 2:
                sm.inject(unit, failure, k)
            rows.append(sm.update(states[k], k).copy())
        streams.append(np.array(rows))
    values = [float(getattr(EkfConfig(), f)) for f in new.CFG_FIELDS]
    configs = {old: EkfConfig().array() if hasattr(old, "EKF_CONFIG") else np.array(values),   # flat before e1393e8
               new: EkfConfig().array()}

    def run(mod, stream, reps=1):
        cfg = configs[mod]
        arrays = mod.new_arrays(cfg)
        x, P, st, hist, work = arrays
        window = bound(mod.ekf_window, x, P, cfg, st, hist, work, then=(stream[0], 0))  # as NavigationEkf
        window(stream[0], 0)
        t = time.perf_counter()
        for r in range(reps):
            for k in range(r * n + 9, (r + 1) * n, 10):   # the steps that end a window
                window(stream[k - r * n], k)
        return time.perf_counter() - t, b"".join(a.tobytes() for a in arrays)

    for i, stream in enumerate(streams):
        assert run(old, stream)[1] == run(new, stream)[1], f"navigation EKF, stream {i}: not bit-identical"
    _navigation_python(old, streams, rounds)
    print(f"navigation EKF: {n} steps of the plant's sensors (healthy; from half way GNSS WRONG, accelerometer"
          " GARBAGE, gyro GARBAGE, gyro OFF, GNSS OFF) bit-identical")
    _best_ratio("ekf_window (bound entry point, a window)", lambda: run(old, streams[0])[0],
                lambda: run(new, streams[0])[0], rounds, n // 10)


@numba.njit
def _drive_inner(fn, samples, setpoints, command, buf, cst, reps):
    for _ in range(reps):
        for k in range(samples.shape[0]):
            fn(samples[k], setpoints, command, buf, cst)


@numba.njit
def _drive_inner_line(fn, samples, setpoints, command, buf, cst, line, law, reps):
    for _ in range(reps):
        for k in range(samples.shape[0]):
            fn(samples[k], setpoints, command, buf, cst, line, law)


def ekf_lqr(old_lqr, old_predictor, old_fc, rounds: int) -> None:
    """The EKF-LQR (`autopilot.control.ekf_lqr`) and its delay-line form (`ekf_predictor`);
    `old_fc` that commit's `autopilot.control.flight_controller` (the split vehicle's Python
    cascade, `FlightController.step`, timed with each commit's)."""
    from autopilot.control import ekf_lqr as new_lqr
    from autopilot.control import ekf_predictor as new_predictor
    from quadwire.airframe import TABLE2
    from quadwire.signals import S_ANGLES, S_T, SENSOR_FIELDS
    n = 20_000
    rng = np.random.default_rng(11)
    samples = np.zeros((n, len(SENSOR_FIELDS)))
    t = np.arange(n) * 1e-3
    for at in (2_000, 7_000, 7_010, 15_000):   # stalls: samples missed, predicted through held commands
        t[at:] += 0.006
    samples[:, S_T] = t
    samples[:, S_ANGLES:S_ANGLES + 3] = 0.05 * np.sin(np.outer(t, [1.3, 0.7, 0.4])) \
        + rng.normal(0, 6e-3, (n, 3))
    sp = np.array([0.02, -0.01, 0.1])
    thrust = TABLE2.m * TABLE2.g

    def loops(lqr, predictor):
        made = {"paper": lqr.EkfLqr(),
                "acting, rotor limits": lqr.EkfLqr(omega_d_source="acting", omega_max=900.0),
                "tuning 3 delay line": predictor.tuning3_ekf_lqr(prefilter=True, omega_d_source="acting")}
        made["acting, rotor limits"].set_rotor_limits(TABLE2, 900.0)
        made["tuning 3 delay line"].set_rotor_limits(TABLE2, 900.0)
        return made

    def flight(loop):
        u = np.zeros(3)
        out = np.empty((n, 3))
        for k in range(n):
            loop.step(samples[k], sp, thrust, u)
            out[k] = u
        line = getattr(loop, "_line", np.zeros(0))
        return out.tobytes() + loop._buf.tobytes() + line.tobytes(), loop._cst.tobytes()

    old, new = loops(old_lqr, old_predictor), loops(new_lqr, new_predictor)
    for name in old:
        (a, ca), (b, cb) = flight(old[name]), flight(new[name])
        assert ca == cb, f"EKF-LQR {name}: constants not the same bytes"
        assert a == b, f"EKF-LQR {name}: not bit-identical"
        print(f"EKF-LQR, {name}: {n} steps (4 stalls) bit-identical: torques, buffer, constants")
    setpoints, command = np.zeros(8), np.zeros(4)
    setpoints[0:3], command[0] = sp, thrust

    def kernel(lqr, predictor, which):
        loop = loops(lqr, predictor)[which]
        step, args = loop.cascade_kernel()
        drive = _drive_inner_line if len(args) == 4 else _drive_inner
        drive(step, samples[:10], setpoints, command, *args, 1)
        t0 = time.perf_counter()
        drive(step, samples, setpoints, command, *args, 3)
        return time.perf_counter() - t0

    def python_step(lqr):
        loop = lqr.EkfLqr()
        u = np.zeros(3)
        loop.step(samples[0], sp, thrust, u)
        t0 = time.perf_counter()
        for k in range(1, n):
            loop.step(samples[k], sp, thrust, u)
        return time.perf_counter() - t0

    _best_ratio("_ekf_inner_step (paper), compiled loop", lambda: kernel(old_lqr, old_predictor, "paper"),
                lambda: kernel(new_lqr, new_predictor, "paper"), rounds, 3 * n)
    _best_ratio("ekf_predictor_inner_step (tuning 3), compiled loop",
                lambda: kernel(old_lqr, old_predictor, "tuning 3 delay line"),
                lambda: kernel(new_lqr, new_predictor, "tuning 3 delay line"), rounds, 3 * n)
    _best_ratio("EkfLqr.step (from Python)", lambda: python_step(old_lqr), lambda: python_step(new_lqr), rounds, n - 1)

    from autopilot.control import flight_controller as new_fc
    from autopilot.control.gains import OuterGains

    def controller(fc_mod, lqr, predictor):
        fc = fc_mod.FlightController(loops(lqr, predictor)["tuning 3 delay line"], OuterGains(2.0, 1.0, 0.1))
        sample = samples[0].copy()   # one sample array, refilled, as the vehicle's shells do
        fc.step(sample)
        t0 = time.perf_counter()
        for k in range(1, n):
            sample[:] = samples[k]
            fc.step(sample)
        return time.perf_counter() - t0, fc.command.tobytes() + fc.inner._buf.tobytes()

    assert controller(old_fc, old_lqr, old_predictor)[1] == controller(new_fc, new_lqr, new_predictor)[1], \
        "FlightController.step (tuning 3 EKF-LQR): not bit-identical"
    _best_ratio("FlightController.step, tuning 3 EKF-LQR (the split vehicle's Python cascade)",
                lambda: controller(old_fc, old_lqr, old_predictor)[0],
                lambda: controller(new_fc, new_lqr, new_predictor)[0], rounds, n - 1)


def _navigation_python(old_ekf, streams, rounds: int) -> None:
    """`autopilot.vehicle.navigation.Navigation` of that commit (on its EKF and estimator) and of
    this tree on the same raw sensors: its SENSORS taken each step (the EKF's window every 10th),
    and at each window the vehicle's boundary reads of the status (validity, rejected bits,
    ESTIMATOR_STATUS's solution, the tilt gap told): the same answers and output, and their cost."""
    import autopilot.vehicle.navigation as new_nav
    from autopilot.frames import GeodeticOrigin
    from autopilot.parameters import ParameterRegistry
    from autopilot.vehicle.vehicle_status import VehicleStatus
    rev, tmp = old_ekf.__rev__, old_ekf.__tmp__
    old_est = _load(rev, "autopilot/estimation/estimator.py", "old_estimator", tmp,
                    {"autopilot.estimation.ekf": old_ekf})
    old_nav = _load(rev, "autopilot/vehicle/navigation.py", "old_navigation", tmp,
                    {"autopilot.estimation.ekf": old_ekf, "autopilot.estimation.estimator": old_est})

    def fly(mod, stream, n):
        nav = mod.Navigation(ParameterRegistry(), VehicleStatus(GeodeticOrigin(47.0, 8.0, 400.0)))
        answers = []
        t0 = time.perf_counter()
        for k in range(n):
            nav.take(k, stream[k])
            if k % 10 == 9:
                t = k * 1e-3
                nav.tell_tilt((0.01, -0.02, 0.0))
                answers.append((nav.validity(t), nav.rejected(t), nav.solution(t), nav.output.tobytes()))
        return time.perf_counter() - t0, answers

    n = min(len(s) for s in streams)
    for i, stream in enumerate(streams):
        assert fly(old_nav, stream, n)[1] == fly(new_nav, stream, n)[1], f"Navigation, stream {i}: not the same"
    print(f"Navigation: {len(streams)} streams of {n} steps, the same validity, rejected bits, solution, output")
    _best_ratio("Navigation.take + the boundary's status reads (a window)", lambda: fly(old_nav, streams[0], n)[0],
                lambda: fly(new_nav, streams[0], n)[0], rounds, n // 10)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--against-rev", required=True, metavar="REV", help="the commit to compare with")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--only", choices=("ekf_lqr", "ekf"), help="one check: the EKF-LQR's, or the navigation EKF's")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="named_state_") as d:
        tmp = Path(d)
        rev = args.against_rev
        if args.only is None or args.only == "ekf_lqr":
            old_lqr = _load(rev, "autopilot/control/ekf_lqr.py", "old_ekf_lqr", tmp)
            old_predictor = _load(rev, "autopilot/control/ekf_predictor.py", "old_ekf_predictor", tmp,
                                  {"autopilot.control.ekf_lqr": old_lqr})
            old_fc = _load(rev, "autopilot/control/flight_controller.py", "old_flight_controller", tmp)
            ekf_lqr(old_lqr, old_predictor, old_fc, args.rounds)
        if args.only == "ekf_lqr":
            return
        if args.only == "ekf":
            navigation_ekf(_load(rev, "autopilot/estimation/ekf.py", "old_ekf", tmp), args.rounds)
            return
        attitude_filter(_load(rev, "autopilot/estimation/attitude_filter.py", "old_attitude_filter", tmp),
                        args.rounds)
        sensors(_load(rev, "sitl/sensors.py", "old_sensors", tmp), args.rounds)
        old_env = _load(rev, "sitl/environment.py", "old_environment", tmp)
        old_plant = _load(rev, "sitl/plant.py", "old_plant", tmp, {"sitl.environment": old_env})
        environment(old_env, old_plant, args.rounds)
        navigation_ekf(_load(rev, "autopilot/estimation/ekf.py", "old_ekf", tmp), args.rounds)


if __name__ == "__main__":
    main()
