"""The default suite's file order (tests/conftest.py: the longest files first, so xdist's
`--dist loadfile --no-loadscope-reorder` hands the short ones out last)."""
import json
from pathlib import Path

import conftest

TESTS = Path(__file__).resolve().parent


def test_the_listed_files_exist_and_the_session_runs_them_longest_first(request):
    listed = json.loads((TESTS / "file_seconds.json").read_text())
    missing = [name for name in listed if not (TESTS / name).is_file()]
    assert not missing, f"tests/file_seconds.json lists files that are gone: {missing}"
    assert "--no-loadscope-reorder" in request.config.getini("addopts") or not request.config.pluginmanager.hasplugin(
        "xdist"), "pyproject's addopts lost --no-loadscope-reorder: xdist would order the files by test count"
    files = list(dict.fromkeys(item.location[0] for item in request.session.items))
    count = {f: sum(1 for item in request.session.items if item.location[0] == f) for f in files}
    seconds = [listed.get(f.removeprefix("tests/"), conftest.SECONDS_A_TEST * count[f]) for f in files]
    assert seconds == sorted(seconds, reverse=True)
    # each file's tests together (a stable sort of whole files)
    runs = [item.location[0] for item in request.session.items]
    assert len(files) == sum(1 for a, b in zip([None, *runs], runs) if a != b)
