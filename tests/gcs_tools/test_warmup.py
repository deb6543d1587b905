"""`gcs warmup` (gcs_tools.warmup): the kernels it names exist and are cached on disk, its cache
check tells a compiled kernel from one that is not, and its command line is checked."""
import importlib
import os
import sys

import pytest

from gcs_tools import warmup

KERNEL_SOURCE = """
import numba

@numba.njit(cache=True)
def twice(x):
    return 2 * x
"""


def test_every_job_names_a_disk_cached_kernel_that_the_session_warm_up_compiled():
    if os.environ.get("QP_WARMUP") == "0":
        pytest.skip("QP_WARMUP=0: the session did not warm up")
    for name, (_job, _args, kernel, cost) in warmup.JOBS.items():
        module, function = kernel.split(":")
        dispatcher = getattr(importlib.import_module(module), function)
        assert dispatcher._cache.__class__.__name__ == "FunctionCache", (name, kernel)   # cache=True
        assert warmup.cached(kernel), (name, kernel)
        assert 0.0 < cost < 120.0


def test_cached_is_false_until_the_kernel_was_compiled_once(tmp_path, monkeypatch):
    (tmp_path / "qp_warm_probe.py").write_text(KERNEL_SOURCE)
    monkeypatch.syspath_prepend(str(tmp_path))
    probe = importlib.import_module("qp_warm_probe")
    try:
        assert not warmup.cached("qp_warm_probe:twice")
        assert probe.twice(21) == 42
        assert warmup.cached("qp_warm_probe:twice")
        assert not warmup.cached("qp_warm_probe:KERNEL_MISSING")
    finally:
        sys.modules.pop("qp_warm_probe", None)


def test_a_warm_cache_runs_no_job():
    if os.environ.get("QP_WARMUP") == "0":
        pytest.skip("QP_WARMUP=0: the session did not warm up")
    heard = []
    assert warmup.warm_up(jobs=2, progress=heard.append) < 30.0
    assert heard == []


@pytest.mark.parametrize("jobs", ["0", "65", "x"])
def test_the_command_line_refuses_a_bad_job_count(jobs, capsys):
    with pytest.raises(SystemExit) as e:
        warmup.main(["--jobs", jobs])
    assert e.value.code == 2
    assert "--jobs" in capsys.readouterr().err
