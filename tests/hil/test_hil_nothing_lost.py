"""Nothing lost (docs/hil.md "Files in DIR"): every check of ``hil run`` comes before
anything is written or deleted, and a run replaces the previous results in its output
directory only once it has recorded results of its own. Each refusal below starts from
a directory with the results of an earlier run and proves they survive, byte for byte."""
from __future__ import annotations

import socket
from pathlib import Path

import pytest

from canbus import bus as canbus_bus
from hil import runner

PREVIOUS = {name: f"previous {name}\n".encode() for name in runner.RUN_FILES}
MINE = b"a note of the user's, not a run's file\n"


@pytest.fixture
def previous(tmp_path) -> Path:
    """An output directory holding an earlier run's files and a file of the user's."""
    out = tmp_path / "out"
    out.mkdir()
    for name, data in PREVIOUS.items():
        (out / name).write_bytes(data)
    (out / "mine.txt").write_bytes(MINE)
    return out


def _unchanged(out: Path) -> None:
    for name, data in PREVIOUS.items():
        assert (out / name).read_bytes() == data, f"{name} was touched"
    assert (out / "mine.txt").read_bytes() == MINE
    assert sorted(p.name for p in out.iterdir()) == sorted([*PREVIOUS, "mine.txt"]), \
        "a partial directory or a new file was left behind"


def _bad_file(tmp_path: Path, name: str, text: str) -> str:
    p = tmp_path / name
    p.write_text(text)
    return str(p)


@pytest.fixture
def busy_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        yield s.getsockname()[1]


REFUSALS = {
    # name: (options, expected exit code, words of the one line)
    "realtime_on_virtual": (dict(transport="virtual", realtime=True), runner.EXIT_CONFIG,
                            "--realtime needs two processes"),
    "kill_on_virtual": (dict(scenario="fault_kill_tcu", transport="virtual"), runner.EXIT_CONFIG,
                        "needs two processes"),
    "bad_scenario": (dict(scenario="@tmp/bad.toml"), runner.EXIT_CONFIG, "initial.gear"),
    "bad_vehicle": (dict(vehicle="@tmp/veh.toml"), runner.EXIT_CONFIG, "refused vehicle"),
    "bad_calibration": (dict(calibration="@tmp/cal.toml"), runner.EXIT_CONFIG, "refused calibration"),
    "bad_dbc": (dict(dbc="@tmp/bad.dbc"), runner.EXIT_CONFIG, "refused DBC"),
    "unknown_scenario": (dict(scenario="no_such_scenario"), runner.EXIT_CONFIG, "no shipped scenario"),
    "port_in_use": (dict(transport="hub", port="@port"), runner.EXIT_TRANSPORT, "in use"),
}


@pytest.mark.parametrize("case", sorted(REFUSALS))
def test_a_refused_run_leaves_the_previous_results(case, previous, tmp_path, busy_port, capsys):
    files = {"@tmp/bad.toml": _bad_file(tmp_path, "bad.toml", 'name = "b"\nduration_s = 2\n[initial]\ngear = 9\n'),
             "@tmp/veh.toml": _bad_file(tmp_path, "veh.toml", "[vehicle]\nmass_kg = -3\n"),
             "@tmp/cal.toml": _bad_file(tmp_path, "cal.toml", 'strategy = "cvt"\n'),
             "@tmp/bad.dbc": _bad_file(tmp_path, "bad.dbc", "this is not a DBC\n"),
             "@port": busy_port}
    kw, code, words = REFUSALS[case]
    kw = {k: files.get(v, v) if isinstance(v, str) else v for k, v in kw.items()}
    kw.setdefault("scenario", "one_upshift")
    kw.setdefault("transport", "virtual")
    res = runner.run(runner.RunOptions(out=str(previous), quiet=True, **kw))
    text = capsys.readouterr().out
    assert res.code == code, text
    assert words in text and len(text.strip().splitlines()) == 1, text
    _unchanged(previous)


@pytest.mark.skipif(canbus_bus.vcan_exists(), reason="this machine has vcan0: socketcan is not refused")
def test_socketcan_refused_on_this_kernel_leaves_the_previous_results(previous, capsys):
    res = runner.run(runner.RunOptions(scenario="one_upshift", transport="socketcan", out=str(previous),
                                       quiet=True))
    assert res.code == runner.EXIT_TRANSPORT
    assert "SocketCAN" in capsys.readouterr().out or "vcan0" in res.message
    _unchanged(previous)


def test_a_run_that_records_nothing_leaves_the_previous_results(previous, capsys):
    """Past every check, the TCU dies at its start (an interpreter that refuses its
    environment): nothing was recorded, so nothing of the earlier run is replaced."""
    res = runner.run(runner.RunOptions(scenario="one_upshift", transport="hub", out=str(previous),
                                       quiet=True, extra_env={"PYTHONHASHSEED": "not-a-seed"}))
    text = capsys.readouterr().out
    assert res.code == runner.EXIT_CHILD and "tcu died at start" in text, text
    assert f"nothing recorded: {previous} is left as it was" in text
    assert res.report is None
    _unchanged(previous)


def test_a_run_with_results_replaces_the_previous_ones(previous):
    """A finished run moves its files in, removes the earlier run's files it did not make
    (a hub log after a run in one process) and leaves the user's file alone."""
    res = runner.run(runner.RunOptions(scenario="one_upshift", transport="virtual", out=str(previous),
                                       quiet=True))
    assert res.code == 0 and res.out_dir == previous
    made = {"trace.log", "plant.csv", "events.json", "report.json", "report.md", "plot.png"}
    assert sorted(p.name for p in previous.iterdir()) == sorted([*made, "mine.txt"])
    for name in made:
        assert (previous / name).read_bytes() != PREVIOUS[name]
    assert (previous / "mine.txt").read_bytes() == MINE
    assert '"scenario": "one_upshift"' in (previous / "report.json").read_text()


def test_an_output_path_that_is_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "a_file"
    f.write_text("keep me\n")
    res = runner.run(runner.RunOptions(scenario="one_upshift", transport="virtual", out=str(f), quiet=True))
    assert res.code == runner.EXIT_USAGE and "is not a directory" in capsys.readouterr().out
    assert f.read_text() == "keep me\n"


def test_an_output_directory_that_cannot_be_written_is_one_line(previous, capsys, monkeypatch):
    """The partial directory cannot be made (a read-only or full disk; simulated, since
    root writes anywhere): one line, exit 2, the old results as they were."""
    import tempfile

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")
    monkeypatch.setattr(tempfile, "mkdtemp", refuse)
    res = runner.run(runner.RunOptions(scenario="one_upshift", transport="virtual", out=str(previous),
                                       quiet=True))
    text = capsys.readouterr().out
    assert res.code == runner.EXIT_USAGE and "cannot write there (Permission denied)" in text
    assert len(text.splitlines()) == 1
    _unchanged(previous)
