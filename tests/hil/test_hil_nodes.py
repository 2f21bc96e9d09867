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


def test_replayed_and_forged_frames_cannot_hold_the_lockstep_up():
    """A copy of an older HIL_Sync (any age, 16 cycles too: the 4-bit counter
    then looks right) or a forged one with a wrong StepCounter is refused, and the
    genuine next HIL_Sync is answered; a copy of an older TCU frame never counts as the
    echo, and the genuine echo still does. Before the fix one replayed HIL_Sync made
    every later genuine one refused (the plant then ran its scenario alone)."""
    from dbc.codec import Codec, Reason
    from plant.restbus import LockstepMaster, TCU_FRAMES
    from tcu.node import LockstepFollower, TcuNode
    pb, tb = _buses()
    try:
        plant = _plant()
        master = LockstepMaster(plant, pb)
        follower = LockstepFollower(TcuNode(), tb)
        syncs, answers = [], []
        forger = Codec()
        for k in range(60):
            frames = plant.frames(k)
            syncs.append(frames[-1])
            if k >= 20:
                pb.send(syncs[k - 1 - (k % 17)])          # ages 1..17, 16 among them
                pb.send(forger.encode("HIL_Sync", {"RunMode": 0, "RunState": 1, "StepCounter": k + 3},
                                      counter=frames[-1].data[1] & 0x0F))
            master.send_all(frames)
            follower.pump(0)
            assert follower.last_k == k, f"cycle {k}: the TCU did not follow"
            mine = _drain(pb)
            answers.append(mine)
            if k >= 20:
                for m in answers[k - 16]:                  # the TCU's frames of 16 cycles ago
                    tb.send(m)
            pending = set(TCU_FRAMES)
            master.poll(k, pending, 0)
            for m in mine:
                tb.send(m)
            master.poll(k, pending, 0)
            assert not pending, f"cycle {k}: the genuine echoes were refused ({pending})"
        sync = follower.node.codec.failures["HIL_Sync"]
        # every copy and forgery refused, but a copy of the HIL_Sync just answered (age 1):
        # that one is the plant's retry, byte for byte, and gets the same answer again
        age_1 = sum(1 for k in range(20, 60) if k % 17 == 0)
        assert sync.get(Reason.SEQUENCE, 0) > 0 and sum(sync.values()) == 2 * 40 - age_1
        assert plant.rx_failures and all(set(r) <= {"SEQUENCE", "REPEATED", "WRONG_SEQUENCE"}
                                         for r in plant.rx_failures.values())
    finally:
        pb.shutdown()
        tb.shutdown()
