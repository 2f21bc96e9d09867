"""tools.soak_suite: the suite N times in a row under a CPU hog, PASS/FAIL per run
(here on one small test file, twice, and on a selection that fails)."""
from __future__ import annotations

import json

from tools import soak_suite


def test_two_runs_under_a_hog_pass_and_are_reported(tmp_path, capsys):
    out = tmp_path / "soak"
    code = soak_suite.main(["--repeat", "2", "--hog", "--hog-max-s", "120", "--out", str(out),
                            "--", "tests/structure/test_protocol.py"])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "run 1/2 PASS" in text and "run 2/2 PASS" in text and "2/2 runs passed" in text
    rep = json.loads((out / "soak.json").read_text())
    assert [r["passed"] for r in rep["runs"]] == [True, True] and rep["hog_cores"] == 1
    assert "passed" in (out / "run-1.log").read_text()


def test_a_failing_run_is_a_fail(tmp_path, capsys):
    code = soak_suite.main(["--repeat", "1", "--out", str(tmp_path), "--",
                            "tests/structure/test_protocol.py", "-k", "no_test_has_this_name"])
    text = capsys.readouterr().out
    assert code == 1 and "run 1/1 FAIL (exit 5)" in text, text


def test_the_hog_ends_by_itself():
    hogs = soak_suite.start_hogs(1, 0.2)
    try:
        assert hogs[0].wait(60) == 0
    finally:
        soak_suite.stop_hogs(hogs)
