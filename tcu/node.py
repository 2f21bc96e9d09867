"""The TCU process around the pure controller ``tcu.core.step``.

    frames in -> codec.decode (E2E, ranges, staleness) -> tcu.adapter -> TcuInputs
    tcu.core.step(inputs, state, cal) -> TcuOutputs, state
    TcuOutputs -> tcu.adapter -> signal dicts (+ SyncEcho) -> codec.encode -> frames out

Layers:
  ``TcuNode``           codec + adapter + core (+ the diagnostic server, tcu.uds); no bus, no clock
  ``LockstepFollower``  steps once per new HIL_Sync StepCounter (docs/INTERFACES.md)
  ``RealtimeTcu``       steps on absolute 10 ms wall-clock deadlines

Diagnostics (``diag``, a tcu.uds.ecu.DiagEcu): a frame on a UDS id goes to the server, not the
codec; the server runs after the cycle's command frames are out, on the same clock
(simulated in lockstep), and reads the controller's state without writing it, so a tester
never changes a control cycle (tests/diag/test_diag_lockstep.py).

Nothing here raises on a bad frame or a dead peer: a bad frame is counted by the codec
and ignored. A silent plant: in real time the TCU's own clock goes on, the codec's
timeouts raise the faults and the controller reacts; in lockstep, after
``peer_timeout_s`` of wall time without a new HIL_Sync, the follower does the same on
its own 10 ms clock from the last cycle for ``run_on_s`` (a real TCU's clock does not
stop with the bench). Then the loop ends with ``PeerLost`` (exit code 2 in
``tcu.__main__``).
"""
from __future__ import annotations

import sys
import time
from typing import Any, Callable

import can

from canbus.bus import send_all
from dbc.protocol import CYCLE_S, STRATEGY_BY_NAME, TCU_FRAMES as TX_FRAMES, RunState

PEER_TIMEOUT_S = 2.0           # wall time without a HIL_Sync (lockstep) or any plant frame (real time)
RUN_ON_S = 1.0                 # lockstep: own-clock time the TCU runs on after the plant went silent
FIRST_FRAME_TIMEOUT_S = 120.0  # wall time to wait for the plant at the start


class _DiagResult:
    """What ``TcuNode.receive`` returns for a diagnostic frame (not the codec's)."""
    name, ok, reason, values, detail = None, False, None, None, "diagnostic frame"


DIAG_RESULT = _DiagResult()


class PeerLost(RuntimeError):
    """The plant went silent."""


def _num(v: Any) -> float:
    if isinstance(v, (int, float)):
        return v
    val = getattr(v, "value", None)
    return val if isinstance(val, (int, float)) else 0


class TcuNode:
    """Codec + adapter + controller. ``receive(msg, now)`` decodes one frame;
    ``step(now, sync_echo)`` runs one 10 ms cycle and returns the three frames."""

    def __init__(self, calibration: Any = None, strategy: str | None = None, codec: Any = None,
                 adapter: Any = None, diag: Any = None):
        from tcu import calibration as tcal, core
        if adapter is None:
            from tcu import adapter
        if codec is None:
            from dbc.codec import Codec
            codec = Codec()
        self.codec = codec
        self.core = core
        self.adapter = adapter
        cal = calibration if calibration is not None else tcal.load_calibration(None)
        if strategy is not None:
            cal = _with_strategy(cal, strategy, tcal)
        self.cal = cal
        self.state = core.initial_state(cal)
        self.outputs = None
        self.inputs = None
        self.steps = 0
        self.saturated = 0
        self.diag = diag
        self.resets = 0
        self._load_adaptation()
        self.xcp = None          # tcu.xcp.attach: calibration at cycle boundaries, DAQ after a cycle

    def _load_adaptation(self) -> None:
        """The learned values from the NVM section ``adaptation`` (tcu.adaptation); a bad
        section gives the defaults, the adaptation fault and one line on stderr."""
        from tcu import adaptation
        nvm = getattr(self.diag, "nvm", None)
        data = nvm.section(adaptation.SECTION) if nvm is not None else {}
        vals, problem = adaptation.load(self.cal, data)
        if problem:
            print(f"tcu: NVM {problem}", file=sys.stderr, flush=True)
        adaptation.apply(self.state, vals)
        self.state.ad_fault = problem is not None
        self._ad_written = adaptation.snapshot(self.state)

    def _save_adaptation(self) -> None:
        from tcu import adaptation
        s, nvm = self.state, getattr(self.diag, "nvm", None)
        if nvm is None or getattr(nvm, "path", None) is None or adaptation.snapshot(s) == self._ad_written:
            return
        nvm.write(adaptation.SECTION, adaptation.to_json(s))
        self._ad_written = adaptation.snapshot(s)

    def reset(self) -> None:
        self.state = self.core.initial_state(self.cal)
        self._load_adaptation()
        self.codec.reset_rx()
        self.steps = 0
        if self.diag is not None:
            self.diag.new_operation_cycle()

    def receive(self, msg: can.Message, now: float):
        if self.diag is not None and self.diag.wants(msg.arbitration_id, msg.is_extended_id):
            self.diag.feed(msg.arbitration_id, msg.data, msg.is_extended_id, msg.is_fd)
            return DIAG_RESULT
        return self.codec.decode(msg, now)

    def diag_frames(self, now: float) -> list[can.Message]:
        """After the cycle's command frames: the diagnostic server's frames; an ECUReset
        it granted is carried out after its response."""
        if self.diag is None:
            return []
        frames = [can.Message(arbitration_id=i, data=d, is_extended_id=False)
                  for i, d in self.diag.cycle(now)]
        if getattr(self.diag.server, "adaptation_reset", False):
            self.diag.server.adaptation_reset = False
            from tcu import adaptation            # routine 0x0201: back to the calibration's map
            adaptation.apply(self.state, adaptation.load(self.cal, {})[0])
            self.state.ad_fault, self.state.ad_rejects = False, 0
            self._ad_written = adaptation.snapshot(self.state)
        if self.diag.server.reset_requested is not None:
            self.diag.server.reset_requested = None
            self.resets += 1
            self.reset()
        return frames

    def step(self, now: float, sync_echo: int) -> list[can.Message]:
        if self.xcp is not None:                 # XCP writes take effect here, between cycles
            self.cal = self.xcp.before_cycle(self.cal)
        inputs = _inputs(self.adapter, self.codec, now)
        outputs, self.state = self.core.step(inputs, self.state, self.cal)
        self.inputs, self.outputs = inputs, outputs
        self.steps += 1
        if self.diag is not None:
            speeds = self.codec.latest("GBX_Speeds")
            oil = float(speeds["GbxOilTemp"]) if speeds else None
            self.diag.monitor(now, self.state, inputs, outputs, oil)
            T_cl = self.diag.control(now, self.cal, self.state, inputs, outputs) \
                if hasattr(self.diag, "control") else None
            if T_cl is not None:                 # routine 0x0202 closes the clutch (tcu.uds.ecu)
                import dataclasses
                outputs = self.outputs = dataclasses.replace(outputs, T_CL_req=T_cl)
        if self.xcp is not None:                 # DAQ samples this cycle; sent after its frames
            self.xcp.after_cycle(now, inputs, outputs, self.state)
        if self.state.kind == 0:                 # between shifts: what was learned, to the NVM
            self._save_adaptation()
        frames = []
        for name, values in _signals(self.adapter, outputs).items():
            if name not in TX_FRAMES:
                continue
            values = dict(values)
            values["SyncEcho"] = sync_echo & 0xFFFF
            try:
                frames.append(self.codec.encode(name, values))
            except ValueError as e:
                # a command outside the DBC range: send it clipped, count it, say it once
                if not self.saturated:
                    print(f"tcu: output clipped to the DBC range ({e})", flush=True)
                self.saturated += 1
                frames.append(self.codec.encode(name, values, saturate=True))
        return frames


# -- seams to tcu.adapter (the TCU engineer's thin mapping) ------------------------
def _inputs(adapter, codec, now):
    for fn in ("inputs_from_codec", "make_inputs", "to_inputs", "inputs"):
        f = getattr(adapter, fn, None)
        if callable(f):
            return f(codec, now)
    raise RuntimeError("tcu.adapter has no inputs_from_codec(codec, now)")


def _signals(adapter, outputs) -> dict[str, dict]:
    for fn in ("outputs_to_signals", "frames_from_outputs", "to_signals", "signals"):
        f = getattr(adapter, fn, None)
        if callable(f):
            return f(outputs)
    raise RuntimeError("tcu.adapter has no outputs_to_signals(outputs)")


def _with_strategy(cal, strategy: str, tcal):
    strategy = strategy.lower()
    if strategy not in STRATEGY_BY_NAME:
        raise ValueError(f"strategy {strategy!r} is not one of {', '.join(STRATEGY_BY_NAME)}")
    f = getattr(tcal, "with_strategy", None)
    if callable(f):
        return f(cal, strategy)
    import dataclasses
    if dataclasses.is_dataclass(cal) and any(fl.name == "strategy" for fl in dataclasses.fields(cal)):
        cur = getattr(cal, "strategy")
        val = STRATEGY_BY_NAME[strategy] if isinstance(cur, int) else strategy
        return dataclasses.replace(cal, strategy=val)
    raise RuntimeError("the calibration has no strategy to override")


# ------------------------------------------------------------------------ the loops
class LockstepFollower:
    """Steps once per new HIL_Sync StepCounter (the next cycle only: a replayed or
    forged HIL_Sync is refused, see ``_next_sync``); a repeated HIL_Sync (the plant's
    retry) gets the same frames again, byte for byte; HIL_Sync RunState=STOP ends the
    run. A plant restarted against a running TCU (INIT after cycle 0) is refused: start
    a new TCU with it."""

    def __init__(self, node: TcuNode, bus: can.BusABC, peer_timeout_s: float = PEER_TIMEOUT_S,
                 first_timeout_s: float = FIRST_FRAME_TIMEOUT_S, run_on_s: float = RUN_ON_S):
        self.node, self.bus = node, bus
        self.peer_timeout_s = peer_timeout_s
        self.first_timeout_s = first_timeout_s
        self.run_on_s = run_on_s
        self.lost_at: int | None = None      # the last plant cycle before it went silent
        self.buffer: list[can.Message] = []
        self.last_k: int | None = None
        self.last_frames: list[can.Message] = []
        self.last_sync_data: bytes | None = None
        self.stopped = False
        self.sync_id = node.codec.frame_id("HIL_Sync")

    def handle(self, msg: can.Message) -> bool:
        """Process one received frame; True when it made the TCU send."""
        if msg.arbitration_id != self.sync_id or msg.is_extended_id:
            if self.node.diag is not None and self.node.diag.wants(msg.arbitration_id, msg.is_extended_id):
                self.node.receive(msg, 0.0)  # queued for the next cycle's server run
            else:
                self.buffer.append(msg)
            return False
        if self.last_sync_data is not None and bytes(msg.data) == self.last_sync_data:
            self.buffer.clear()      # the plant's retry, byte for byte: answer it again
            send_all(self.bus, self.last_frames)
            return True
        k_guess = self.last_k + 1 if self.last_k is not None else 0
        res = self.node.codec.decode(msg, k_guess * CYCLE_S, self._next_sync)
        if not res.ok:
            return False             # counted by the codec; the reference did not move
        k = int(_num(res.values["StepCounter"]))
        if int(_num(res.values["RunState"])) == RunState.STOP:
            self.stopped = True
            return False
        self._step(k)
        self.last_sync_data = bytes(msg.data)
        return True

    def _next_sync(self, values: dict) -> str | None:
        """The 32-bit StepCounter judges a HIL_Sync whose E2E checks passed (the 4-bit
        alive counter cannot tell a copy 16 cycles old): the first one of the run, then
        only the next cycle, or STOP after the last one. None = accept, else why not.
        A replayed or forged HIL_Sync is refused this way without touching the codec's
        counter reference, so the genuine next one always passes (docs/can.md)."""
        k = int(_num(values["StepCounter"]))
        state = int(_num(values["RunState"]))
        last = self.last_k
        if last is None:
            return None
        if state == RunState.STOP:
            return None if k > last else f"STOP at StepCounter {k}, cycle {last} done"
        if state == RunState.RUN and k == last + 1:
            return None
        what = "INIT" if state == RunState.INIT else "RUN" if state == RunState.RUN else f"RunState {state}"
        return f"StepCounter {k} ({what}) after cycle {last}: not the next cycle"

    def _step(self, k: int) -> None:
        """Cycle k: decode the frames buffered since the last cycle at t = k x 10 ms,
        step, send the three frames."""
        now = k * CYCLE_S
        for m in self.buffer:
            self.node.receive(m, now)
        self.buffer.clear()
        frames = self.node.step(now, k)
        send_all(self.bus, frames)           # the three in one write where the bus can (the hub)
        self.last_k, self.last_frames = k, frames
        diag = self.node.diag_frames(now)
        if diag:
            send_all(self.bus, diag)

    def _stop_only(self, values: dict) -> str | None:
        """On the own clock only the plant's STOP (after the last cycle followed) counts."""
        if int(_num(values["RunState"])) != RunState.STOP:
            return "HIL_Sync after the plant went silent: not followed"
        k = int(_num(values["StepCounter"]))
        last = self.lost_at if self.lost_at is not None else -1
        return None if k > last else f"STOP at StepCounter {k}, cycle {last} done"

    def pump(self, timeout: float) -> bool:
        """Receive and process for at most ``timeout`` s; True if any frame came."""
        msg = self.bus.recv(timeout)
        got = False
        while msg is not None:
            got = True
            self.handle(msg)
            if self.stopped:
                return True
            msg = self.bus.recv(0)
        return got

    def run(self, clock: Callable[[], float] = time.monotonic) -> None:
        last_sync = clock()
        started = self.last_k is not None
        while not self.stopped:
            k_before = self.last_k
            self.pump(0.1)
            now = clock()
            if self.last_k != k_before or self.stopped:
                last_sync, started = now, True
                continue
            limit = self.peer_timeout_s if started else self.first_timeout_s
            if now - last_sync > limit:
                if not started:
                    raise PeerLost(f"no HIL_Sync from the plant for {limit:.1f} s since the start")
                k_lost = self.last_k
                self.run_on_own_clock(clock)
                if self.stopped:
                    return
                out = self.node.outputs
                what = ""
                if out is not None:
                    what = (f"; after {self.run_on_s:.1f} s on its own clock: phase "
                            f"{_enum_name('ShiftPhase', out.phase)}, fault {_enum_name('FaultCode', out.fault_code)}")
                raise PeerLost(f"no HIL_Sync from the plant for {limit:.1f} s (after StepCounter={k_lost}){what}")

    def run_on_own_clock(self, clock: Callable[[], float] = time.monotonic) -> None:
        """The plant went silent: step on the own 10 ms wall clock from the last cycle
        for ``run_on_s`` with the frames still buffered and whatever else comes (a
        HIL_Sync that comes back is not followed: the run is broken; STOP ends it)."""
        k0 = self.last_k if self.last_k is not None else -1
        n = max(1, int(round(self.run_on_s / CYCLE_S)))
        self.lost_at = k0
        # the plant's frames from here on belong to no cycle followed: the STOP is
        # judged by its StepCounter alone (``_stop_only``), from a fresh counter reference
        self.node.codec.reset_rx("HIL_Sync")
        t0 = clock()
        for i in range(1, n + 1):
            deadline = t0 + i * CYCLE_S
            while True:
                wait = deadline - clock()
                msg = self.bus.recv(max(0.0, wait))
                if msg is not None:
                    if msg.arbitration_id == self.sync_id and not msg.is_extended_id:
                        res = self.node.codec.decode(msg, (k0 + i) * CYCLE_S, self._stop_only)
                        if res.ok:
                            self.stopped = True
                            return
                    else:
                        self.buffer.append(msg)
                if wait <= 0.0:
                    break
            self._step(k0 + i)


def _enum_name(table: str, v) -> str:
    from dbc import enums
    try:
        return getattr(enums, table)(int(v)).name
    except (ValueError, TypeError):
        return str(v)


def after_run(node: TcuNode, bus: can.BusABC, max_s: float, t0_sim: float = 0.0,
              clock: Callable[[], float] = time.monotonic) -> int:
    """A real ECU's after-run (power latch): the run is over (the plant's STOP), and the
    TCU stays on the bus for its tester. Only the diagnostic server runs, every 10 ms on
    the own clock, its time going on from the last cycle (``t0_sim``); no control frame is
    sent and no monitor runs, so the fault memory stays what the run left. Ends after
    ``max_s`` s (the caller ends it earlier with SIGTERM: ``tcu --after-run``). A request
    sent during the last cycles of the run, and still buffered, is answered here.
    Returns the number of server cycles."""
    if node.diag is None or max_s <= 0.0:
        return 0
    start = clock()
    n = 0
    while True:
        deadline = start + (n + 1) * CYCLE_S
        now = clock()
        while now < deadline:
            msg = bus.recv(deadline - now)
            if msg is not None and node.diag.wants(msg.arbitration_id, msg.is_extended_id):
                node.receive(msg, 0.0)
            now = clock()
        n += 1
        frames = node.diag_frames(t0_sim + n * CYCLE_S)
        if frames:
            send_all(bus, frames)
        if now - start >= max_s:
            return n


class RealtimeTcu:
    """10 ms cycle on absolute wall-clock deadlines; decodes each frame as it comes
    (codec time = monotonic clock), steps on the latest valid values and the codec's
    staleness. Starts its clock on the plant's first frame; ends on HIL_Sync STOP."""

    def __init__(self, node: TcuNode, bus: can.BusABC, peer_timeout_s: float = PEER_TIMEOUT_S,
                 first_timeout_s: float = FIRST_FRAME_TIMEOUT_S,
                 clock: Callable[[], float] = time.monotonic, wakeup_log: Any = None):
        self.node, self.bus = node, bus
        self.wakeup_log = wakeup_log         # text file: each cycle's wake-up time (s), for tools.bench
        self.peer_timeout_s = peer_timeout_s
        self.first_timeout_s = first_timeout_s
        self.clock = clock
        self.sync_id = node.codec.frame_id("HIL_Sync")
        self.last_k = 0
        self.last_rx = None
        self.stopped = False
        self.overruns = 0
        self.max_late_s = 0.0
        from canbus.rtloop import RtStats
        self.rt = RtStats(clock)             # the real-time figures (canbus.rtloop)
        from dbc.protocol import SENSOR_MESSAGES
        self._periods = {n: node.codec.cycle_time(n) for n in SENSOR_MESSAGES}

    def _handle(self, msg: can.Message) -> None:
        now = self.clock()
        res = self.node.receive(msg, now)
        if res.ok:
            self.last_rx = now
            self.rt.frame(res.name, now, self._periods.get(res.name))
            if res.name == "HIL_Sync":
                self.last_k = int(_num(res.values["StepCounter"]))
                if int(_num(res.values["RunState"])) == RunState.STOP:
                    self.stopped = True

    def run(self, say=print) -> None:
        self.rt.start("tcu", say)
        try:
            self._run()
        finally:
            self.rt.stop()

    def _run(self) -> None:
        start = self.clock()
        while self.last_rx is None:          # wait for the plant
            msg = self.bus.recv(0.1)
            if msg is not None:
                self._handle(msg)
            elif self.clock() - start > self.first_timeout_s:
                raise PeerLost(f"no frame from the plant for {self.first_timeout_s:.1f} s since the start")
        t0 = self.clock()
        i = 0
        while not self.stopped:
            deadline = t0 + i * CYCLE_S
            while True:
                now = self.clock()
                if now >= deadline or self.stopped:
                    break
                msg = self.bus.recv(deadline - now)
                if msg is not None:
                    self._handle(msg)
            if self.stopped:
                break
            now = self.clock()
            if self.wakeup_log is not None:
                self.wakeup_log.write(f"{now:.6f}\n")
            late = now - deadline
            self.max_late_s = max(self.max_late_s, late)
            if late > CYCLE_S:
                self.overruns += 1
            self.rt.woke(late, self.last_k * CYCLE_S)
            self.rt.check_frames(now, self._periods)
            for f in self.node.step(now, self.last_k):
                self.bus.send(f)
            for f in self.node.diag_frames(now):
                self.bus.send(f)
            if now - self.last_rx > self.peer_timeout_s:
                out = self.node.outputs
                raise PeerLost(f"no valid frame from the plant for {self.peer_timeout_s:.1f} s; phase "
                               f"{_enum_name('ShiftPhase', out.phase)}, fault "
                               f"{_enum_name('FaultCode', out.fault_code)}")
            i += 1
            self.rt.worked(now, t0 + i * CYCLE_S)
