"""A shipped mission flown on the navigation EKF (`ekf_square`, QP_NAV_SRC 1, issue 21): it
passes its checks, and its flight log says how well the estimate it flew on tracked the truth
(`vehicle_local_position` against `vehicle_local_position_groundtruth` in the .ulg, pyulog):
the issue asks RMS <= 0.3 m horizontal in calm air with the default sensors (measured 0.03 m,
`bench/estimator.py`)."""
from __future__ import annotations

import numpy as np
from pyulog import ULog

from gcs_tools.scenario_tests.embedded import EmbeddedBackend
from gcs_tools.scenario_tests.engine import run_scenario
from gcs_tools.scenario_tests.runner import shipped_files
from gcs_tools.scenario_tests.schema import load_file


def test_the_square_mission_on_the_ekf_passes_and_its_estimate_is_within_0_3_m(tmp_path):
    (path,) = [f for f in shipped_files() if f.stem == "ekf_square"]
    sc = load_file(path)
    assert sc.parameters()["QP_NAV_SRC"] == 1
    ulg = tmp_path / "ekf_square.ulg"
    res = run_scenario(sc, lambda s: EmbeddedBackend(s, ulog_path=ulg), file=str(path))
    assert res.passed, res.failures()
    log = ULog(str(ulg), ["vehicle_local_position", "vehicle_local_position_groundtruth", "estimator_status"])
    est = log.get_dataset("vehicle_local_position").data
    truth = log.get_dataset("vehicle_local_position_groundtruth").data
    at = {int(t): i for i, t in enumerate(truth["timestamp"])}
    ie, it = (np.array(v) for v in zip(*[(i, at[int(t)]) for i, t in enumerate(est["timestamp"]) if int(t) in at]))
    assert len(ie) > 400                                      # 10 Hz over ~57 s armed
    h = np.hypot(est["x"][ie] - truth["x"][it], est["y"][ie] - truth["y"][it])
    rms = float(np.sqrt(np.mean(h ** 2)))
    assert 0.0 < rms <= 0.3, rms                              # the estimate, not the truth: never 0
    assert np.sqrt(np.mean((est["z"][ie] - truth["z"][it]) ** 2)) <= 0.3
    assert est["xy_valid"].all() and est["z_valid"].all()     # validity as flown: all valid in calm air
    status = log.get_dataset("estimator_status").data
    assert status["pos_horiz_accuracy"][-1] < 0.5 and (status["innovation_check_flags"] == 0).all()
