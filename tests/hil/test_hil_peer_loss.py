"""A peer that goes silent in the middle of a shift, at the level of the node loops
(python-can virtual bus, one process): the survivor detects it by its own timeouts
and reaches its safe state. The same through real processes killed with SIGKILL:
tests/hil/test_hil_faults.py."""
from __future__ import annotations

import uuid

import can
import pytest

from dbc.codec import Codec
from dbc.enums import FaultCode, ShiftPhase, TqReqType


def _buses(n=2):
    ch = f"t-{uuid.uuid4().hex[:8]}"
    return [can.Bus(interface="virtual", channel=ch) for _ in range(n)]


def _to_phase(plant, master, follower, phase, k_max=600):
    """Lockstep cycles until the TCU reports ``phase``; returns the last cycle."""
    from plant.restbus import TCU_FRAMES
    for k in range(k_max):
        master.send_all(plant.frames(k))
        follower.pump(0)
        pending = set(TCU_FRAMES)
        master.poll(k, pending, 0)
        assert not pending, f"cycle {k}: the TCU did not answer"
        if follower.node.outputs.phase == phase:
            return k
    raise AssertionError(f"the TCU never reached {ShiftPhase(phase).name}")


@pytest.fixture()
def loop():
    from plant import scenario
    from plant.restbus import LockstepMaster, PlantNode
    from tcu.node import LockstepFollower, TcuNode
    pb, tb = _buses()
    plant = PlantNode(scenario.load("one_upshift"))
    master = LockstepMaster(plant, pb, echo_timeout_s=0.2)
    follower = LockstepFollower(TcuNode(), tb, run_on_s=0.3)
    yield plant, master, follower, pb, tb
    pb.shutdown()
    tb.shutdown()


def test_plant_runs_on_without_the_tcu_and_its_ecus_drop_the_commands(loop):
    from plant.restbus import TcuLost
    plant, master, follower, pb, tb = loop
    k_sync = _to_phase(plant, master, follower, ShiftPhase.SYNC)
    m = plant.model
    assert m.cmd.tq_req_type == TqReqType.EXACT and m.cmd.T_ACL_req > 50.0   # mid-shift
    rows = []
    master.progress = lambda k, nd: rows.append(
        (k, int(nd.model.cmd.tq_req_type), float(nd.model.T_ACL_cap), float(nd.model.T_e),
         float(nd.model.T_e_driver)))
    tb.shutdown()                                  # the TCU is gone
    with pytest.raises(TcuLost, match=rf"TCU silent from StepCounter={k_sync + 1}"):
        master.run(start=k_sync + 1)
    lost = plant.tcu_lost
    assert lost["k"] == k_sync + 1 and set(lost["missing"]) == {"TCU_EngineTorqueReq",
                                                                "TCU_ActuatorReq", "TCU_Status"}
    # the last TCU frames were decoded at t(k_sync): the 50 ms timeout acts 6 cycles later
    drop_k = next(k for k, typ, *_ in rows if typ == TqReqType.NONE)
    assert drop_k - k_sync == 6
    assert plant.cmd_lost["TCU_EngineTorqueReq"] == pytest.approx((k_sync + 6) * 0.01)
    assert plant.cmd_lost["TCU_ActuatorReq"] == pytest.approx((k_sync + 6) * 0.01)
    # the ACL pressure decays (the valve vents): under 2 Nm within 0.3 s of the timeout
    t_acl = next(k for k, _, cap, *_ in rows if k > drop_k and cap < 2.0)
    assert (t_acl - drop_k) * 0.01 <= 0.3
    # and nothing stays stuck to the end of the run
    assert all(typ == TqReqType.NONE and cap < 2.0 for k, typ, cap, *_ in rows if k >= t_acl)
    assert m.cmd.T_ACL_req == 0.0 and m.cmd.F_shift == 0.0
    assert plant.k == plant.n_cycles                # the scenario ran to its end


def test_tcu_runs_on_its_own_clock_after_the_plant_went_silent(loop):
    plant, master, follower, pb, tb = loop
    k_sync = _to_phase(plant, master, follower, ShiftPhase.SYNC)
    while pb.recv(0) is not None:
        pass
    follower.run_on_own_clock()                    # the plant sends nothing more
    codec = Codec()
    status = []
    m = pb.recv(0)
    while m is not None:
        r = codec.decode(m, 0.0)
        if r.ok and r.name == "TCU_Status":
            status.append((int(r.values["SyncEcho"]), int(r.values["FaultCode"]),
                           int(r.values["ShiftPhase"]), int(r.values["LimpMode"])))
        m = pb.recv(0)
    assert [s[0] for s in status] == list(range(k_sync + 1, k_sync + 31))   # 0.3 s, every cycle
    first = next(s for s in status if s[1] != FaultCode.NONE)
    # the plant's frames are 50 ms old at k_sync + 6 (timeout: 5 cycle times, strictly over)
    assert first[1] == FaultCode.TIMEOUT_GBX_SPEEDS
    assert first[0] - k_sync <= 5 + 3
    # the safe state: LIMP (phase and flag) within 3 more cycles, held to the end
    safe = next(s for s in status if s[2] == ShiftPhase.LIMP and s[3] == 1)
    assert safe[0] - first[0] <= 3
    assert all(s[2] == ShiftPhase.LIMP for s in status if s[0] >= safe[0])
    out = follower.node.outputs
    assert out.T_ACL_req == 0.0 or out.T_ACL_req < follower.node.cal.acl.release_threshold + 1.0
    assert out.tq_req_type == TqReqType.NONE


def test_a_silent_plant_ends_the_follower_with_peer_lost_after_the_run_on(loop):
    from tcu.node import PeerLost
    plant, master, follower, pb, tb = loop
    _to_phase(plant, master, follower, ShiftPhase.SYNC)
    follower.peer_timeout_s = 0.2
    with pytest.raises(PeerLost, match=r"after 0.3 s on its own clock: phase LIMP, fault TIMEOUT_GBX_SPEEDS"):
        follower.run()
