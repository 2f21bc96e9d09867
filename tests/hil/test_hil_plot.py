"""The plots: phases legible (every shift phase its own distinct colour, and a full-colour
strip), legends beside the panels (never over a trace), markers for injected faults,
the TCU's detections and kills, a vehicle-speed panel in compare.png."""
from __future__ import annotations

import itertools
import json
import shutil

import matplotlib.colors as mcolors
import pytest

from hil import plot

import matplotlib.pyplot as plt


@pytest.fixture(scope="module")
def fault_run(tmp_path_factory):
    from hil import runner
    d = tmp_path_factory.mktemp("fsd")
    res = runner.run(runner.RunOptions(scenario="fault_speed_dropout", transport="virtual", out=str(d),
                                       quiet=True))
    assert res.code == 0
    return d


def _rgb(c):
    return mcolors.to_rgb(c)


def test_phases_of_a_shift_have_distinct_colours():
    shifts = (("HANDOVER", "DISENGAGE", "SYNC", "ENGAGE", "RELEASE"),
              ("TORQUE_CUT", "CLUTCH_OPEN", "DISENGAGE", "SYNCHRONISER", "CLUTCH_CLOSE", "TORQUE_RESUME"))
    for seq in shifts:
        for a, b in itertools.combinations(seq, 2):
            d = sum((x - y) ** 2 for x, y in zip(_rgb(plot.PHASE_COLOURS[a]), _rgb(plot.PHASE_COLOURS[b]))) ** 0.5
            assert d > 0.25, (a, b, d)          # ENGAGE next to SYNC was lavender on light blue
        for name in seq:                          # strong enough on white (not a pastel)
            assert min(_rgb(plot.PHASE_COLOURS[name])) < 0.75, name


def _outside(fig, ax):
    fig.canvas.draw()
    leg = ax.get_legend()
    assert leg is not None
    return leg.get_window_extent().x0 >= ax.get_window_extent().x1 - 1


def test_run_plot_markers_and_legends(fault_run):
    fig = plot.figure_run(fault_run)
    try:
        strip, panels = fig.axes[0], fig.axes[1:5]
        assert [a.get_ylabel() for a in panels[:3]] == ["speed [rpm]", "torque [Nm]", "gear [-]"]
        for ax in panels:
            assert _outside(fig, ax), ax.get_ylabel()
        r = json.loads((fault_run / "report.json").read_text())
        detections = [f for f in r["faults"] if f["source"] == "tcu"]
        tri = [ln for ln in strip.get_lines() if ln.get_marker() == "v"]
        assert len(tri) == len(detections) >= 3
        assert sorted(ln.get_xdata()[0] for ln in tri) == sorted(f["t_s"] for f in detections)
        hatched = [c for c in strip.collections if c.get_hatch()]
        assert len(hatched) == 3                   # drop, crc, freeze_counter
        texts = " ".join(t.get_text() for t in strip.texts)
        assert "drop GBX_Speeds" in texts and "TIMEOUT_GBX_SPEEDS" in texts
        # the strip shows ENGAGE in full colour
        faces = {mcolors.to_hex(c.get_facecolor()[0]) for c in strip.collections if not c.get_hatch()}
        assert mcolors.to_hex(plot.PHASE_COLOURS["ENGAGE"]) in faces
    finally:
        plt.close(fig)


def test_kill_marker(fault_run, tmp_path):
    d = tmp_path / "k"
    shutil.copytree(fault_run, d)
    r = json.loads((d / "report.json").read_text())
    r["killed"] = {"node": "tcu", "t_s": 4.0, "phase": "SYNC"}
    (d / "report.json").write_text(json.dumps(r))
    fig = plot.figure_run(d)
    try:
        strip = fig.axes[0]
        assert [ln.get_xdata()[0] for ln in strip.get_lines() if ln.get_marker() == "X"] == [4.0]
        assert any("SIGKILL tcu" in t.get_text() for t in strip.texts)
        assert any(ln.get_linestyle() == "-." and ln.get_xdata()[0] == 4.0 for ln in fig.axes[1].get_lines())
    finally:
        plt.close(fig)


def test_compare_has_a_speed_panel_and_legends_beside(fault_run):
    fig = plot.figure_compare({"acl": fault_run, "amt": fault_run})
    try:
        assert fig.axes[-1].get_ylabel() == "vehicle speed [km/h]"
        assert len(fig.axes) == 5
        for ax in fig.axes:
            assert _outside(fig, ax)
            assert [t.get_text() for t in ax.get_legend().get_texts()] == ["ACL-AMT", "AMT"]
    finally:
        plt.close(fig)
