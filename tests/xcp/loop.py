"""The closed loop in one process (as hil.inproc) with the TCU's XCP slave attached and a
raw XCP master on a third bus node, stepped in lockstep: deterministic, no wall clock."""
from __future__ import annotations

import uuid
from dataclasses import dataclass, field
from typing import Callable

import can

from dbc import xcp as xcp_ids
from canbus.bus import LocalBus
from dbc.codec import Codec
from plant import scenario as scn
from plant.restbus import LockstepMaster, PlantNode, TCU_FRAMES
from tcu.node import LockstepFollower, TcuNode
from tcu.xcp.attach import attach


@dataclass
class LoopResult:
    tcu_frames: list[tuple[int, int, bytes]] = field(default_factory=list)   # (k, id, data)
    dto: list[tuple[int, bytes]] = field(default_factory=list)               # (k, DAQ packet) the master got
    node: TcuNode | None = None
    xcp: object = None


class BusMaster:
    """Raw XCP master on its own bus node. ``command(data)`` sends one CRO frame, lets the
    TCU's loop serve it (``follower.pump(0)``: in one thread the answer is there at once)
    and returns the response packets; DAQ packets that came are kept in ``daq``."""

    def __init__(self, bus: can.BusABC, follower):
        self.bus, self.follower = bus, follower
        self.daq: list[tuple[int, bytes]] = []
        self.k = -1

    def command(self, data: bytes) -> list[bytes]:
        self.bus.send(can.Message(arbitration_id=xcp_ids.CRO_ID, is_extended_id=False, data=bytes(data)))
        self.follower.pump(0)
        return self.drain()

    def drain(self) -> list[bytes]:
        out = []
        m = self.bus.recv(0)
        while m is not None:
            if m.arbitration_id == xcp_ids.DTO_ID and not m.is_extended_id:
                p = bytes(m.data)
                if p and p[0] >= 0xFC:
                    out.append(p)
                else:
                    self.daq.append((self.k, p))
            m = self.bus.recv(0)
        return out


def run(scenario: str = "full_acceleration", with_xcp: bool = True,
        master_step: Callable[[int, BusMaster], None] | None = None,
        cycles: int | None = None, bus_kind: str = "local", channel: str | None = None) -> LoopResult:
    """The scenario in lockstep; ``master_step(k, master)`` runs after cycle k (its
    commands are served between cycle k and k+1, as a master's would be on the bench)."""
    sc = scn.load(scenario)
    plant = PlantNode(sc, codec=Codec())
    node = TcuNode(None, strategy=sc.strategy, codec=Codec())
    ch = channel or f"xcp-test-{uuid.uuid4().hex[:8]}"
    if bus_kind == "local":
        pbus, tbus, mbus, rbus = (LocalBus(channel=ch) for _ in range(4))
    else:                                           # python-can virtual: thread-safe, for pyxcp
        pbus, tbus, mbus, rbus = (can.Bus(interface="virtual", channel=ch) for _ in range(4))
    res = LoopResult(node=node)
    bus = tbus
    if with_xcp:
        bus = attach(node, tbus)
        res.xcp = bus
    master = LockstepMaster(plant, pbus)
    follower = LockstepFollower(node, bus)
    xm = BusMaster(mbus, follower)
    n = sc.n_cycles + 1 if cycles is None else cycles
    codec = Codec()
    tcu_ids = {codec.frame_id(n_) for n_ in TCU_FRAMES}
    try:
        for k in range(n):
            master.send_all(plant.frames(k))
            follower.pump(0)
            pending = set(TCU_FRAMES)
            master.poll(k, pending, 0)
            assert not pending, f"TCU did not answer cycle {k}: {pending}"
            follower.pump(0)                        # the cycle's DAQ packets go out
            m = rbus.recv(0)
            while m is not None:
                if m.arbitration_id in tcu_ids:
                    res.tcu_frames.append((k, m.arbitration_id, bytes(m.data)))
                m = rbus.recv(0)
            xm.k = k
            xm.drain()
            if master_step is not None:
                master_step(k, xm)
        pbus.send(plant.stop_frame())
        follower.pump(0)
    finally:
        for b in (pbus, tbus, mbus, rbus):
            b.shutdown()
    res.dto = xm.daq
    return res
