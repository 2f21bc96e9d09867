"""The node loops on python-can's virtual bus: bad frames and silent peers never raise
out of the TCU, and the lockstep retry is answered byte for byte without a second step."""
from __future__ import annotations

import uuid

import can
import pytest




def _buses(n=2):
    ch = f"t-{uuid.uuid4().hex[:8]}"
    return [can.Bus(interface="virtual", channel=ch) for _ in range(n)]


def _plant(scenario_name="one_upshift"):
    from plant import scenario
    from plant.restbus import PlantNode
    return PlantNode(scenario.load(scenario_name))


def test_tcu_ignores_garbage_and_answers_a_retry_identically():
    from plant.restbus import LockstepMaster, TCU_FRAMES
    from tcu.node import LockstepFollower, TcuNode
    pb, tb = _buses()
    try:
        plant = _plant()
        master = LockstepMaster(plant, pb)
        follower = LockstepFollower(TcuNode(), tb)
        # garbage first: unknown id, wrong length, bad CRC, an error frame
        for m in (can.Message(arbitration_id=0x7FF, data=b"\x01\x02", is_extended_id=False),
                  can.Message(arbitration_id=0x110, data=b"\x00", is_extended_id=False),
                  can.Message(arbitration_id=0x010, data=bytes(8), is_extended_id=False),
                  can.Message(is_error_frame=True)):
            pb.send(m)
        follower.pump(0)
        assert follower.last_k is None             # nothing valid yet: no step
        frames = plant.frames(0)
        master.send_all(frames)
        follower.pump(0)
        assert follower.last_k == 0 and follower.node.steps == 1
        first = [bytes(m.data) for m in _drain(pb)]
        assert len(first) == len(TCU_FRAMES)
        master.send_all(frames)                    # the plant's retry, same bytes
        follower.pump(0)
        again = [bytes(m.data) for m in _drain(pb)]
        assert again == first and follower.node.steps == 1
    finally:
        pb.shutdown()
        tb.shutdown()


def _drain(bus):
    out = []
    m = bus.recv(0)
    while m is not None:
        out.append(m)
        m = bus.recv(0)
    return out


def test_tcu_follower_gives_up_on_a_silent_plant():
    from tcu.node import LockstepFollower, PeerLost, TcuNode
    (tb,) = _buses(1)
    try:
        f = LockstepFollower(TcuNode(), tb, first_timeout_s=0.3)
        with pytest.raises(PeerLost, match="no HIL_Sync from the plant"):
            f.run()
    finally:
        tb.shutdown()


def test_plant_master_names_the_missing_tcu_frames():
    from plant.restbus import LockstepMaster, LockstepTimeout
    (pb,) = _buses(1)
    try:
        m = LockstepMaster(_plant(), pb, startup_timeout_s=0.3)
        with pytest.raises(LockstepTimeout, match="TCU_ActuatorReq, TCU_EngineTorqueReq, TCU_Status"):
            m.cycle(0)
    finally:
        pb.shutdown()


def test_realtime_plant_paces_on_absolute_deadlines():
    """A fake clock: one slow cycle is late, the next starts at once, and every later one
    is back on the grid t0 + k x 10 ms (absolute deadlines, no drift)."""
    from plant.restbus import RealtimePlant
    now = [100.0]
    sync_t = []

    class Bus:
        def recv(self, timeout=None):
            if timeout:
                now[0] += timeout               # sleeping until the deadline
            return None

        def send(self, msg):
            if msg.arbitration_id == 0x010:
                sync_t.append(now[0])
                if len(sync_t) == 20:
                    now[0] += 0.035             # cycle 19 overruns by 35 ms

    plant = _plant()
    rt = RealtimePlant(plant, Bus(), clock=lambda: now[0])
    rt.run()
    t0 = sync_t[0]
    assert rt.overruns == 2                     # cycles 20 and 21 start > 10 ms late, 22 by 5 ms
    for k, t in enumerate(sync_t[:-1]):         # the last one is the STOP
        if k < 20 or k >= 23:
            assert t == pytest.approx(t0 + k * 0.01, abs=1e-9), k
        else:
            assert t >= t0 + k * 0.01
