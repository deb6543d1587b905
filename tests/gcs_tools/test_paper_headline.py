"""The headline of `gcs paper` is assembled from the numbers: change one and the text changes.

Synthetic inputs shaped like `gcs_tools.paper.run_mode`'s result (no flights), with the
numbers of the acting-mode run: LMI bounded at 0.42 m, EKF-LQR diverged at 24.9 s, its
cascade unstable under the thrust cut (rho 1.0157).
"""
import copy

import pytest

from gcs_tools.paper import GAIN_SETS, figure9_lines, headline


def _row(error, bounded=True, at=None):
    row = {"max_error": error, "bounded": bounded}
    if at is not None:
        row["diverged_at"] = at
    return row


def _check(verdict, rho, decay, cut=1.0, omega_d=0.0):
    return {"verdict": verdict, "spectral_radius": rho, "slowest_decay_rate": decay, "thrust_cut": cut,
            "omega_d": omega_d, "text": ""}


def _gain_set(lmi_fault, ekf_fault, ekf_cut):
    return {"gains": {}, "tuning": {"surveillance": {"lmi": None, "ekf_lqr": None}},
            "flights": {"surveillance_fault": {"lmi": lmi_fault, "ekf_lqr": ekf_fault},
                        "surveillance": {"lmi": _row(0.35), "ekf_lqr": _row(0.071)}},
            "cascade": {"surveillance": {
                "lmi": {"fault_free": _check("marginal", 0.999996, 0.0004),
                        "thrust_cut": _check("marginal", 0.999998, 0.0002, 0.4498),
                        "at_fault": _check("marginal", 0.999998, 0.0002, 0.4498)},
                "ekf_lqr": {"fault_free": _check("stable", 0.9906, 0.95), "thrust_cut": ekf_cut,
                            "at_fault": ekf_cut}}}}


@pytest.fixture
def mode_result():
    unstable_cut = _check("unstable", 1.0157, -1.56, 0.4498)
    res = {"fault_free_gains": _gain_set(_row(0.42), _row(1e4, False, 24.9), unstable_cut),
           "retuned_gains": _gain_set(_row(0.385), _row(0.165), _check("stable", 0.9934, 0.66, 0.4498)),
           "decomposition": {"thrust_only": {"lmi": _row(0.35), "ekf_lqr": _row(70.7, False, 27.5)},
                             "torques_only": {"lmi": _row(0.35), "ekf_lqr": _row(0.071)}}}
    res["paper_gains"] = copy.deepcopy(res["retuned_gains"])
    assert set(GAIN_SETS) <= set(res)
    return res


def test_headline_reads_the_numbers(mode_result):
    text = " ".join(headline(mode_result, "acting"))
    assert "LMI 0.42 m, EKF-LQR diverged at 24.9 s" in text
    assert "ordering is reproduced" in text
    assert "order is reversed against the paper" in text
    assert "cut to 0.45x" in text and "rho = 1.015700" in text
    assert "the thrust fault alone: diverged at 27.5 s" in text
    assert "not the LMI certificate" in text
    assert "fault free gains: LMI; retuned gains: EKF-LQR" in text


def test_headline_flips_when_the_ekf_holds_the_fault(mode_result):
    before = headline(mode_result, "acting")
    mode_result["fault_free_gains"]["flights"]["surveillance_fault"]["ekf_lqr"] = _row(0.05)
    after = " ".join(headline(mode_result, "acting"))
    assert after != " ".join(before)
    assert "NOT reproduced" in after
    assert "not the LMI certificate" not in after
    assert "Every tuned gain set gives the same winner under the fault: EKF-LQR" in after


def test_explanation_follows_the_cascade_verdict(mode_result):
    # If the cut left the cascade stable, the text must not blame the cut.
    stable = _check("stable", 0.995, 0.5, 0.4498)
    mode_result["fault_free_gains"]["cascade"]["surveillance"]["ekf_lqr"]["thrust_cut"] = stable
    mode_result["fault_free_gains"]["cascade"]["surveillance"]["ekf_lqr"]["at_fault"] = stable
    text = " ".join(headline(mode_result, "acting"))
    assert "through the gain cut" not in text
    assert "the linear checks do not explain it" in text


def test_search_without_result_is_not_a_verdict(mode_result):
    mode_result["retuned_gains"]["tuning"]["surveillance"]["lmi"] = {
        "found": False, "outcome": "no result: all 54 evaluations scored the penalty (54 diverged)"}
    text = " ".join(headline(mode_result, "command"))
    assert "no result: all 54 evaluations" in text and "not a verdict" in text


def _sweep(first_lmi, limit_scale):
    pts = [{"scale": s, "bounded": first_lmi is None or s < first_lmi, "max_rate": 5.0, "max_violation": 0.0}
           for s in (0.0, 0.5, 1.0)]
    gs = {"points": {"lmi": pts, "ekf_lqr": pts}, "first_divergence": {"lmi": first_lmi, "ekf_lqr": None},
          "cascade_scale": {"lmi": first_lmi, "ekf_lqr": None}}
    return {"scales": [0.0, 0.5, 1.0], "omega_d_needed": [0.0, 7791.0, 10941.0], "rate_bound": 37.7,
            "omega_d_limit": {"lmi": 7878.0, "ekf_lqr": 17072.0}, "limit_scale": {"lmi": limit_scale, "ekf_lqr": None},
            "gain_sets": {"fault_free_gains": gs, "retuned_gains": gs}}


def test_figure9_paragraph_reads_the_sweeps():
    text = " ".join(figure9_lines({"acting": _sweep(None, None), "command": _sweep(1.0, 1.0)}))
    assert "acting wrench the LMI sweep is flat" in text
    assert "command wrench the LMI loop diverges from 100 %" in text and "unstable above 7878 rad/s" in text
    assert "No mode gives both" in text
    # if the acting mode also showed a threshold, it would not say it is flat
    text = " ".join(figure9_lines({"acting": _sweep(0.5, None), "command": _sweep(1.0, 1.0)}))
    assert "is flat" not in text
