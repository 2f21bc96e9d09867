"""pyxcp as the calibration engineer's master against the TCU's XCP slave, over the hub.

    python -m tools.xcp_demo [--out hil-out/xcp_demo] [--scenario full_acceleration] [--upshift-rpm 3000]

Starts a loopback hub, ``python -m tcu --xcp`` (lockstep) and, once the master is
ready, ``python -m plant --scenario full_acceleration``: three processes on one bus plus
this one, the master (pyxcp 0.29, given a ready python-can bus: its own
``interface="remote"`` setup fails against python-can-remote). The master

1. connects, reads the ASAM-MC2 name (GET_ID) and the upshift line at its A2L address;
2. tries a DOWNLOAD and a SET_CAL_PAGE while locked: both refused (ERR_ACCESS_LOCKED);
3. unlocks CAL/PAG (GET_SEED / UNLOCK, ``tcu.xcp.seedkey``);
4. runs one dynamic DAQ list of the 20 signals in ``SIGNALS`` on the 10 ms event,
   timestamped in simulated time, written to ``OUT/daq.csv``;
5. when the DAQ shows 2nd gear engaged, writes ``schedule.upshift_rpm`` (every pedal
   point) to ``--upshift-rpm``; the TCU takes it at its next cycle boundary;
6. after the run: the TCU saves its working page (``OUT/calibration.toml``, which
   ``python -m hil run --calibration`` takes); the A2L goes to ``OUT/tcu.a2l``.

It prints each upshift with the engine speed it started at, and the bus load it counted
(every frame of the run with ``tools.busload.frame_bits``, over simulated time). Exit 0
if the shift after the write started within 150 rpm of the new line and the one before
it did not, 1 if not, 2 for a wrong argument, 3 if a process or the bus failed.
"""
from __future__ import annotations

import csv
import logging
import math
import os
import struct
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

SIGNALS = (
    # 8 FLOAT32 (one ODT each) and 12 UBYTE (three fill each ODT): 9 DTO frames per 10 ms
    "in.omega_e", "in.omega_p", "in.T_e", "in.pedal", "in.v_veh", "in.T_ACL_act",
    "out.T_ACL_req", "out.tq_req_value",
    "out.current_gear", "out.target_gear", "out.phase", "out.fault_code", "out.shift_counter",
    "out.tq_req_type", "out.limp", "out.sleeve_target_12", "out.sleeve_target_34",
    "in.acl_state", "in.cl_state", "state.kind",
)
PYXCP_TYPE = {"f32": "F32", "i32": "I32", "u8": "U8"}
RPM = 2 * math.pi / 60
READY_TIMEOUT_S = 60.0
RUN_TIMEOUT_S = 600.0


def _say(text: str) -> None:
    print(f"xcp_demo: {text}", flush=True)


class _Child:
    def __init__(self, name: str, argv: list[str], log: Path):
        self.name, self.log_path = name, log
        self.log = open(log, "w")
        self.p = subprocess.Popen(argv, stdout=self.log, stderr=subprocess.STDOUT, text=True,
                                  env={**os.environ, "PYTHONUNBUFFERED": "1"})

    def text(self) -> str:
        self.log.flush()
        return self.log_path.read_text()

    def wait_for(self, marker: str, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if marker in self.text():
                return True
            if self.p.poll() is not None:
                return False
            time.sleep(0.05)
        return False

    def stop(self) -> None:
        if self.p.poll() is None:
            self.p.terminate()
            try:
                self.p.wait(5)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(5)
        self.log.close()


def main(argv: list[str] | None = None) -> int:
    from canbus import cli
    ap = cli.ArgumentParser(prog="python -m tools.xcp_demo", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=cli.out_dir, default="hil-out/xcp_demo",
                    help="folder for the DAQ CSV and the saved page (default hil-out/xcp_demo)")
    ap.add_argument("--scenario", default="full_acceleration",
                    help="shipped scenario name or TOML path the plant plays (default full_acceleration)")
    ap.add_argument("--upshift-rpm", type=cli.positive_float, default=3000.0,
                    help="new upshift line [rpm], every pedal point (500..8000)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        import pyxcp  # noqa: F401
    except ImportError:
        _say("needs pyxcp (pip install pyxcp)")
        return 3
    from canbus import hub as dbc_hub
    from canbus.bus import BusOpenError, open_bus
    from tcu import calibration as tcal
    from tcu.xcp import a2l, measure
    from tcu.xcp.image import CalImage

    cal = tcal.load_calibration()
    up = next(p for p in CalImage(cal).params if p.key == "schedule.upshift_rpm")
    if not up.lo <= args.upshift_rpm <= up.hi:
        _say(f"--upshift-rpm {args.upshift_rpm:g} is outside the calibration's limits {up.lo:g}..{up.hi:g}")
        return 2
    (out / "tcu.a2l").write_text(a2l.generate(cal), encoding="latin-1")
    hub = dbc_hub.Hub(None, log_path=out / "hub.log")
    children: list[_Child] = []
    try:
        hub.start()
    except dbc_hub.HubError as e:
        _say(f"hub: {e}")
        return 3
    buses = []
    try:
        bus_args = ["--interface", "remote", "--channel", hub.url]
        tcu = _Child("tcu", [sys.executable, "-m", "tcu", "--xcp", "--xcp-save", str(out / "calibration.toml"),
                             *bus_args], out / "tcu.log")
        children.append(tcu)
        if not tcu.wait_for("tcu: ready", READY_TIMEOUT_S):
            _say(f"tcu did not start: {tcu.text().strip().splitlines()[-1:] or '(no output)'}")
            return 3
        try:
            mbus = open_bus("remote", hub.url)
            buses.append(mbus)
            cbus = open_bus("remote", hub.url)          # counts every frame for the bus load
            buses.append(cbus)
        except BusOpenError as e:
            _say(str(e))
            return 3
        counter = _FrameCounter(cbus)
        return _session(args, out, hub, mbus, counter, up, measure, bus_args, children)
    finally:
        for c in children:
            c.stop()
        for b in buses:
            try:
                b.shutdown()
            except Exception:
                pass
        hub.stop()


class _FrameCounter(threading.Thread):
    def __init__(self, bus):
        super().__init__(daemon=True)
        self.bus = bus
        self.frames: Counter = Counter()       # (id, dlc) -> count
        self.stop_event = threading.Event()
        self.start()

    def run(self) -> None:
        while not self.stop_event.is_set():
            try:
                m = self.bus.recv(0.1)
            except Exception:
                return
            if m is not None:
                self.frames[(m.arbitration_id, m.dlc)] += 1


def _session(args, out, hub, mbus, counter, up, measure, bus_args, children) -> int:
    from pyxcp.config import create_application_from_config, set_application
    from pyxcp.daq_stim import DaqList, DaqOnlinePolicy
    from pyxcp.master import Master
    from pyxcp import types as pt

    from dbc import xcp as xcp_ids
    from tcu.xcp.seedkey import key_from_seed

    app = create_application_from_config({
        "Transport": {"CAN": {"can_id_master": xcp_ids.CRO_ID, "can_id_slave": xcp_ids.DTO_ID}},
        "General": {"seed_n_key_function": key_from_seed, "disable_error_handling": True}},
        log_level=logging.ERROR)
    app.transport.layer = "CAN"
    set_application(app)
    gear2 = threading.Event()

    class ToCsv(DaqOnlinePolicy):
        def initialize(self):
            self.names = [h[0] for h in self.daq_lists[0].headers]
            self.f = open(out / "daq.csv", "w", newline="")
            self.w = csv.writer(self.f)
            self.w.writerow(["t_s", *self.names])
            self.rows = 0
            self.last_t = None
            self.starts = []             # (t, from, to, rpm)
            self._shifting = False

        def on_daq_list(self, daq_list, ts0, ts1, payload):
            t = ts1 * 1e-9
            v = dict(zip(self.names, payload))
            self.w.writerow([f"{t:.3f}", *payload])
            self.rows += 1
            self.last_t = t
            cur, tgt = v["out.current_gear"], v["out.target_gear"]
            if tgt > cur and not self._shifting:
                self.starts.append((t, cur, tgt, v["in.omega_e"] / RPM))
            self._shifting = tgt != cur
            if cur == 2 == tgt:
                gear2.set()

        def finalize(self):
            if hasattr(self, "f") and not self.f.closed:
                self.f.close()

    daq = ToCsv([DaqList(name="tcu", event_num=0, stim=False, enable_timestamps=True,
                         measurements=[(n, measure.BY_NAME[n].address, 0, PYXCP_TYPE[measure.BY_NAME[n].dtype])
                                       for n in SIGNALS], priority=0, prescaler=1)])
    written_at = None
    with Master("can", config=app, policy=daq, transport_layer_interface=mbus) as x:
        x.connect()
        _say(f"connected to {x.identifier(1)!r} on CAN ids {xcp_ids.CRO_ID:#05x}/{xcp_ids.DTO_ID:#05x}")
        x.setMta(up.address)
        line = struct.unpack(f"<{up.count}f", x.upload(4 * up.count))
        _say(f"schedule.upshift_rpm at {up.address:#010x}: {', '.join(f'{v:g}' for v in line)} rpm")
        for what, call in (("DOWNLOAD", lambda: (x.setMta(up.address), x.download(struct.pack("<f", 1.0)))),
                           ("SET_CAL_PAGE", lambda: x.setCalPage(0x83, 0, 1))):
            try:
                call()
                _say(f"{what} while locked was ACCEPTED")
                return 1
            except pt.XcpResponseError as e:
                _say(f"{what} while locked: refused, {e.get_error_code()}")
        x.cond_unlock("calpag")
        _say(f"unlocked: protection {x.getCurrentProtectionStatus()}")
        daq.setup()
        daq.start()
        _say(f"DAQ: {len(SIGNALS)} signals in {sum(len(m.entries) > 0 for m in daq.daq_lists[0].measurements_opt)} "
             f"ODTs on the 10 ms event")
        plant = _Child("plant", [sys.executable, "-m", "plant", "--scenario", args.scenario, "--quiet",
                                 "--out", str(out / "plant"), *bus_args], out / "plant.log")
        children.append(plant)
        t0 = time.monotonic()
        while not gear2.is_set() and plant.p.poll() is None and time.monotonic() - t0 < RUN_TIMEOUT_S:
            gear2.wait(0.05)
        if gear2.is_set():
            order = [up.count - 1] + list(range(up.count - 1))      # the full-load point first
            for i in order:
                x.setMta(up.address + 4 * i)
                x.download(struct.pack("<f", args.upshift_rpm))
            written_at = daq.last_t
            _say(f"2nd gear: wrote schedule.upshift_rpm = {args.upshift_rpm:g} rpm by t = {written_at:.2f} s "
                 f"(the last DAQ sample when the writes were answered)")
        rc = plant.p.wait(RUN_TIMEOUT_S)
        tcu = children[0]
        try:
            tcu.p.wait(30)                  # the TCU ends with the plant's STOP, its DAQ with it
        except subprocess.TimeoutExpired:
            daq.stop()
            x.disconnect()
    daq.finalize()
    counter.stop_event.set()
    _say(f"plant exit {rc}; {daq.rows} DAQ rows in {out / 'daq.csv'}")
    for t, a, b, rpm in daq.starts:
        _say(f"  upshift {a}->{b} at t = {t:6.2f} s, engine {rpm:6.0f} rpm")
    ok = written_at is not None and rc == 0
    if ok:
        before = [s for s in daq.starts if s[0] < written_at]
        after = [s for s in daq.starts if s[0] > written_at]
        ok = bool(before and after and abs(after[0][3] - args.upshift_rpm) < 150
                  and abs(before[-1][3] - args.upshift_rpm) > 150)
    _busload(counter, daq.rows)
    tail = [ln for ln in children[0].text().splitlines() if "XCP" in ln]
    for ln in tail:
        _say(f"  {ln}")
    _say("next shift at the new line: " + ("yes" if ok else "NO"))
    return 0 if ok else 1


def _busload(counter, cycles: int) -> None:
    from tools.busload import DEFAULT_BITRATE, frame_bits
    from dbc import xcp as xcp_ids
    if cycles <= 0:
        return
    from dbc.protocol import CYCLE_S
    sim_s = cycles * CYCLE_S
    total = xcp = 0
    for (fid, dlc), n in counter.frames.items():
        bits = frame_bits(min(dlc, 8)) * n
        total += bits
        if fid in xcp_ids.CAN_IDS:
            xcp += bits
    _say(f"bus load counted over {sim_s:.2f} s simulated: {100 * total / sim_s / DEFAULT_BITRATE:.1f} % of "
         f"{DEFAULT_BITRATE // 1000} kbit/s (XCP {100 * xcp / sim_s / DEFAULT_BITRATE:.1f} %, worst-case stuffing)")


if __name__ == "__main__":
    sys.exit(main())
