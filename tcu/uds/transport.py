"""ISO-TP (ISO 15765-2) for the TCU's UDS server: can-isotp's state machine, fed by the
node's own loop and timed by the node's clock.

can-isotp's ``TransportLayerLogic`` takes an ``rxfn`` and a ``txfn`` and does nothing
until ``process()`` is called: here ``rxfn`` pops the frames the node's loop handed to
:meth:`IsoTpLink.feed` and ``txfn`` collects what it sends, and :meth:`IsoTpLink.process`
is called once per 10 ms cycle with the cycle's time. Its timers (flow-control and
consecutive-frame timeouts N_Bs / N_Cr, STmin) normally read ``time.perf_counter``;
:class:`ClockTimer` makes them read the node's clock instead, so in lockstep every ISO-TP
timeout runs on simulated time (a paused plant pauses them too) and in real time on
the wall clock.

Functional requests (0x7DF) are single frames only (ISO 15765-2 9.6.2): :func:`functional_sf`
reads them without a state machine; anything else on 0x7DF is ignored.
"""
from __future__ import annotations

from collections import deque
from typing import Callable

import isotp
from isotp.tools import Timer

from dbc import diag


class ClockTimer(Timer):
    """isotp.tools.Timer on a given clock (seconds) instead of time.perf_counter_ns."""

    def __init__(self, timeout: float, clock: Callable[[], float]):
        self.clock = clock
        super().__init__(timeout)

    def _now_ns(self) -> int:
        return int(round(self.clock() * 1e9))

    def start(self, timeout: float | None = None) -> None:
        if timeout is not None:
            self.set_timeout(timeout)
        self.start_time = self._now_ns()

    def elapsed(self) -> float:
        return self.elapsed_ns() / 1e9

    def elapsed_ns(self) -> int:
        return 0 if self.start_time is None else self._now_ns() - self.start_time


class ClockedTransport(isotp.TransportLayerLogic):
    """TransportLayerLogic whose three timers run on ``clock``."""

    def __init__(self, clock: Callable[[], float], *args, **kwargs):
        self._clock = clock
        super().__init__(*args, **kwargs)
        self.timer_tx_stmin = ClockTimer(0, clock)

    def load_params(self) -> None:
        super().load_params()
        self.timer_rx_fc = ClockTimer(self.params.rx_flowcontrol_timeout / 1000, self._clock)
        self.timer_rx_cf = ClockTimer(self.params.rx_consecutive_frame_timeout / 1000, self._clock)

    def _start_rx_fc_timer(self) -> None:
        self.timer_rx_fc = ClockTimer(self.params.rx_flowcontrol_timeout / 1000, self._clock)
        self.timer_rx_fc.start()

    def _start_rx_cf_timer(self) -> None:
        self.timer_rx_cf = ClockTimer(self.params.rx_consecutive_frame_timeout / 1000, self._clock)
        self.timer_rx_cf.start()


PARAMS = {
    "stmin": diag.STMIN_MS,
    "blocksize": diag.BLOCKSIZE,
    "tx_padding": diag.PADDING,
    "tx_data_length": 8,
    "tx_data_min_length": 8,
    "rx_flowcontrol_timeout": 1000,        # N_Bs [ms]
    "rx_consecutive_frame_timeout": 1000,  # N_Cr [ms]
    "wftmax": 0,
    "max_frame_size": diag.MAX_PAYLOAD,
    "blocking_send": False,
    "logger_name": "tcu.uds.isotp",
}
# can-isotp logs every protocol error a tester causes as a warning: here they are counted
# (IsoTpLink.errors), not written to the TCU's stderr
_log = __import__("logging").getLogger(PARAMS["logger_name"])
_log.setLevel(__import__("logging").CRITICAL + 1)
_log.propagate = False


class IsoTpLink:
    """The TCU's physical ISO-TP channel (rx 0x7E1, tx 0x7E9), driven by the node."""

    def __init__(self):
        self.now = 0.0
        self._rx: deque = deque()
        self._tx: list = []
        self.errors: dict[str, int] = {}
        addr = isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=diag.TCU_REQUEST_ID,
                             txid=diag.TCU_RESPONSE_ID)
        self.tp = ClockedTransport(self._clock, rxfn=self._rxfn, txfn=self._tx.append,
                                   address=addr, error_handler=self._error, params=dict(PARAMS))

    def _clock(self) -> float:
        return self.now

    def _rxfn(self, timeout: float):
        return self._rx.popleft() if self._rx else None

    def _error(self, e: Exception) -> None:
        name = type(e).__name__
        self.errors[name] = self.errors.get(name, 0) + 1

    def feed(self, arbitration_id: int, data: bytes, is_extended: bool = False,
             is_fd: bool = False) -> None:
        """A frame on the request id, as the bus gave it."""
        if is_extended or is_fd or arbitration_id != diag.TCU_REQUEST_ID:
            return
        self._rx.append(isotp.CanMessage(arbitration_id=arbitration_id, dlc=len(data),
                                         data=bytes(data), extended_id=False))

    def process(self, now: float) -> list[tuple[int, bytes]]:
        """Run the state machines at ``now``; the frames to send (id, 8 bytes)."""
        self.now = now
        self.tp.process()
        out = [(m.arbitration_id, bytes(m.data)) for m in self._tx]
        self._tx.clear()
        return out

    def requests(self) -> list[bytes]:
        """Complete requests received so far."""
        out = []
        while self.tp.available():
            msg = self.tp.recv()
            if msg is None:
                break
            out.append(bytes(msg))
        return out

    def send(self, payload: bytes) -> None:
        self.tp.send(payload)

    @property
    def idle(self) -> bool:
        """Nothing received, nothing being received or sent: process() would do nothing."""
        tp = self.tp
        return (not self._rx and tp.rx_state == tp.RxState.IDLE and tp.tx_state == tp.TxState.IDLE
                and tp.tx_queue.empty() and not tp.pending_flow_control_tx)

    def reset(self) -> None:
        self._rx.clear()
        self.tp.reset()


def functional_sf(data: bytes) -> bytes | None:
    """The UDS payload of a functional single frame (classic CAN), or None."""
    if len(data) < 1 or data[0] >> 4 != 0:
        return None
    n = data[0] & 0x0F
    if n == 0 or n > 7 or n > len(data) - 1:
        return None
    return bytes(data[1:1 + n])
