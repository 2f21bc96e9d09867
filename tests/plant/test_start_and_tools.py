"""Starting states the HIL runner uses, and the paper-figures tool end to end."""
import json

import pytest

from plant import analysis as an
from plant.model import Plant
from plant.params import load_vehicle
from tools import paper_figures


@pytest.fixture(scope="module")
def veh():
    return load_vehicle()


def test_start_at_standstill_in_first_clutch_open_idling(veh):
    p = Plant(veh, gear=1, v0=0.0)
    assert (p.gear_engaged, p.cl_state, p.acl_state) == (1, 0, 0)
    assert p.x_12 == pytest.approx(-veh.synchroniser.x_engaged_mm * 1e-3)
    assert p.omega_e * an.RPM == pytest.approx(veh.engine.idle_rpm)
    assert p.omega_p == 0.0 and p.v_veh == 0.0
    assert p.cmd.T_CL_req == 0.0 and p.cmd.sleeve_target_12 == 1
    p.advance(1000)                                   # nothing happens until commands arrive
    assert p.v_veh == 0.0 and p.gear_engaged == 1 and p.cl_state == 0
    assert p.omega_e * an.RPM == pytest.approx(p.n_idle_target, abs=5.0)
    assert not p.events


@pytest.mark.parametrize("gear", [1, 2, 3, 4, 5])
def test_start_at_speed_in_gear_clutch_locked(veh, gear):
    v0 = 60 / 3.6 if gear > 1 else 20 / 3.6
    p = Plant(veh, gear=gear, v0=v0)
    assert p.gear_engaged == gear and p.cl_state == 2
    assert p.omega_e == pytest.approx(an.omega_p_at(veh, v0, gear))
    p.driver.pedal = 0.3
    p.advance(500)
    assert p.gear_engaged == gear and p.cl_state == 2
    assert not [e for e in p.events if e.kind in ("break_away", "stall", "clash")]


def test_paper_figures_tool(tmp_path):
    assert paper_figures.main(["--out", str(tmp_path)]) == 0
    for f in ("fig2.png", "fig6.png", "fig7.png", "claims.json", "claims.md"):
        assert (tmp_path / f).stat().st_size > 0
    c = json.loads((tmp_path / "claims.json").read_text())
    for k in ("dE_open_kJ", "dE_closed_kJ", "inertia_ratio", "dt_closed_s", "dt_open_ms"):
        assert k in c
    assert c["sim_dt_closed_s"] == pytest.approx(c["dt_closed_s"], rel=0.02)
    md = (tmp_path / "claims.md").read_text()
    assert "the paper says" in md and "| NO |" not in md


def test_paper_figures_refuses_bad_vehicle(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle]\n")
    assert paper_figures.main(["--vehicle", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "vehicle." in capsys.readouterr().err
