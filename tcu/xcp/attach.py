"""The XCP slave on a TCU node's bus, outside the controller's cycle.

``attach(node, bus)`` returns a bus for the node's loop (``LockstepFollower`` or
``RealtimeTcu``) that

- takes every CRO frame (``dbc.xcp.CRO_ID``) out of the stream the loop sees and answers
  it at once on ``dbc.xcp.DTO_ID``: the loop, the codec and the controller never see XCP;
- after each cycle, sends the DAQ packets of that cycle, but only on the loop's next
  ``recv``, i.e. after the cycle's own three frames are out (``TcuNode.step`` returns
  them to the loop, which sends them before it receives again);

and hooks the node (``node.xcp``): before a cycle the node takes the calibration of the
ECU page (a DOWNLOAD or SET_CAL_PAGE in effect from the next cycle boundary, never
inside a step); after it, the slave gets the cycle's inputs, outputs and state (by
reference) for DAQ and UPLOAD, timestamped with the cycle's ``now`` (simulated time in
lockstep, the monotonic clock in real time). Commands are served in the loop's thread,
between cycles: nothing here runs while ``tcu.core.step`` does.
"""
from __future__ import annotations

import time
from typing import Any

import can

from dbc import xcp as xcp_ids

from .image import CalImage
from .slave import XcpSlave


class XcpOnCan:
    """A bus proxy for the node's loop plus the node's cycle hooks."""

    def __init__(self, node: Any, bus: can.BusABC, slave: XcpSlave | None = None):
        self.node, self.bus = node, bus
        self.slave = slave if slave is not None else XcpSlave(CalImage(node.cal))
        self._daq: list[can.Message] = []
        self.sent = 0                      # DTO frames (responses + DAQ)
        node.xcp = self

    # -- the node's hooks (tcu.node.TcuNode.step)
    def before_cycle(self, cal: Any) -> Any:
        return self.slave.ecu_calibration()

    def after_cycle(self, now: float, inputs: Any, outputs: Any, state: Any) -> None:
        for payload in self.slave.on_event(now, inputs, outputs, state):
            self._daq.append(self._frame(payload))

    # -- the bus the loop uses
    def _frame(self, payload: bytes) -> can.Message:
        return can.Message(arbitration_id=xcp_ids.DTO_ID, is_extended_id=False, data=payload,
                           timestamp=self.slave.now)

    def flush(self) -> None:
        """Send the DAQ packets of the last cycle (its control frames are out by now)."""
        while self._daq:
            self.bus.send(self._daq.pop(0))
            self.sent += 1

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.bus.send(msg, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        self.flush()
        deadline = None if timeout is None else time.monotonic() + timeout
        wait = timeout
        while True:
            msg = self.bus.recv(wait)
            if msg is None:
                return None
            if not (msg.arbitration_id == xcp_ids.CRO_ID and not msg.is_extended_id
                    and not msg.is_remote_frame and not msg.is_error_frame):
                return msg
            for payload in self.slave.command(bytes(msg.data)):
                self.bus.send(self._frame(payload))
                self.sent += 1
            self.flush()
            if deadline is not None:
                wait = max(0.0, deadline - time.monotonic())

    def shutdown(self) -> None:
        self.bus.shutdown()

    def __getattr__(self, name: str) -> Any:       # channel_info, state, ... of the real bus
        return getattr(self.bus, name)


def attach(node: Any, bus: can.BusABC, slave: XcpSlave | None = None) -> XcpOnCan:
    """The XCP slave on ``node`` (a ``tcu.node.TcuNode``) and ``bus``; use the returned
    object as the loop's bus."""
    return XcpOnCan(node, bus, slave)
