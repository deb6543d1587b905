"""`gcs paper` end to end: the one command that reproduces the paper, from shipped caches."""
import json
import subprocess
import sys

import pytest

FLIGHTS = ("surveillance_fault", "surveillance", "lemniscate_fault", "lemniscate")
COLUMNS = ("max_e_x", "max_e_y", "max_e_z", "rms_x", "rms_y", "rms_z", "diverged")


@pytest.fixture(scope="module")
def paper_json(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    proc = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "paper", "--json", "--no-sweep", "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "tuning outer gains" not in proc.stderr, "retuned gains were not taken from the shipped cache"
    return json.loads(proc.stdout), out


def test_json_has_exactly_the_documented_shape(paper_json):
    tables, _ = paper_json
    assert set(tables) == {"paper_gains", "retuned_gains"}
    for table in tables.values():
        assert set(table) == set(FLIGHTS)
        for rows in table.values():
            assert set(rows) == {"lmi", "ekf_lqr"}
            for row in rows.values():
                assert set(row) == set(COLUMNS)


def test_numbers_are_the_acceptance_numbers(paper_json):
    tables, _ = paper_json
    retuned = tables["retuned_gains"]
    assert not any(row["diverged"] for rows in retuned.values() for row in rows.values())
    lmi = retuned["surveillance_fault"]["lmi"]
    assert max(lmi["max_e_x"], lmi["max_e_y"], lmi["max_e_z"]) <= 0.5
    lmi = retuned["lemniscate"]["lmi"]
    assert max(lmi["max_e_x"], lmi["max_e_y"], lmi["max_e_z"]) <= 0.2
    # The paper's published outer gains do not fit our inner designs: the flights show it.
    assert tables["paper_gains"]["surveillance_fault"]["lmi"]["diverged"]
    assert tables["paper_gains"]["lemniscate"]["ekf_lqr"]["diverged"]


def test_plots_are_written(paper_json):
    _, out = paper_json
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert len(pngs) == 16, pngs
    assert all((out / name).stat().st_size > 20000 for name in pngs)
    assert "surveillance_retuned_gains_positions.png" in pngs
