"""Closed-loop benchmarks: ``python -m tools.bench [--quick] [--out DIR] [--experiments]``.

Prints one table and writes DIR/bench.json and DIR/bench.md (default DIR:
hil-out/bench). What it runs, each on the project's own pieces (nothing here
re-implements a node or a loop):

  plant_only           the plant model alone at its 1 ms step over the scripted 60 s
                       drive (tools.bench_plant.bench_drive): simulated s per wall s
  lockstep_inproc      plant + TCU + codec in one process (hil.inproc.run,
                       full_acceleration, no recording) on python-can ``virtual`` and on
                       canbus.bus.LocalBus, interleaved; the two traces compared
  lockstep_hub         the same in two processes over the loopback hub, as ``python -m
                       hil run`` starts them: ``python -m tcu``, ``python -m plant``, the
                       hub writing the trace itself (its bus tap, canbus.hubserver), and
                       without a trace; the plant's own "done: ... s wall" line is the loop
                       time; CPU per process per cycle from /proc
  round_trip           the lockstep protocol alone (the frames of one cycle, pre-encoded,
                       no model, no controller) on each transport: the bus round trip per
                       TCU cycle, and the real-time factor it allows at most
  timer_floor          a bare 10 ms select loop (normal and SCHED_FIFO): this machine's
                       wake-up jitter with nothing else in the loop
  realtime             both nodes paced on the wall clock (plant.restbus.RealtimePlant,
                       tcu.node.RealtimeTcu) over the hub for 60 s, with per-cycle
                       wake-up times and per-frame send/receive times recorded around them:
                       TCU period deviation from 10 ms (p50/p99/max), lateness, overruns,
                       frames that arrived more than one period after they were sent
  busload              the realtime run's trace (recorder, hub timestamps) against
                       tools.busload's figure from the DBC (same bit model: worst-case
                       stuffing), plus the exact stuffed length of the frames seen
  rss, rss_hub         RSS of a 10-minute (simulated) lockstep run in one process, and of
                       the plant and TCU processes over the hub, sampled as they go
  --experiments        the real-time run with SCHED_FIFO (TCU / all), and the hub A/B:
                       python-can-remote's own server (a deep copy per receiver) against
                       canbus.hubserver (threaded: python-can-remote's server with one
                       message for all receivers; the relay), the trace by a recording
                       client, the tap, or none
  experiment_campaign  (with --experiments, or --only experiment_campaign) one campaign of
                       one_upshift points (hil.campaign, a calibration.sync.kp grid) run
                       serially, on a 2-process pool and on a 2-worker dask LocalCluster:
                       points per hour, the pool's parallel efficiency, dask's overhead
                       per point, and the wall time of a 1,000-point campaign from those

``--shifts N``         instead of all the above: tools.bench_shifts, N real-time runs of
                       full_acceleration against lockstep over the loop phases, per shift

``--quick`` shortens the real-time and RSS runs and repeats less (about a minute);
the full run takes about 8 minutes (11 with the experiments). Medians over repeats
everywhere: the machine is shared and noisy. Not a test: the numbers are reported,
never asserted (tests/bench checks the structure only).
"""
from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from canbus import cli

ROOT = Path(__file__).resolve().parent.parent
from dbc.protocol import CYCLE_S, RunMode  # noqa: E402
GOALS = {"lockstep_hub_rt": 10.0, "lockstep_inproc_rt": 30.0, "plant_only_rt": 100.0,
         "jitter_p99_ms": 1.0, "overruns": 0, "busload_diff_pct": 2.0, "busload_max_pct": 35.0,
         "rss_growth_pct": 5.0}
from dbc.protocol import PLANT_MESSAGES as PLANT_FRAMES  # noqa: E402
TCU_FRAMES = ("TCU_EngineTorqueReq", "TCU_ActuatorReq", "TCU_Status")
STOP_BYTE = 0xFF            # round-trip probe: HIL_Sync with this last byte ends the echo child


@dataclass
class Budget:
    plant_repeat: int = 5
    plant_duration_s: float = 60.0
    inproc_repeat: int = 7
    inproc_scenario: str = "full_acceleration"
    hub_repeat: int = 5
    hub_scenario: str = "full_acceleration"
    rtt_cycles: int = 2000
    rtt_repeat: int = 3
    realtime_s: float = 60.0
    rss_sim_s: float = 600.0
    rss_hub_sim_s: float = 600.0     # 0: skip the two-process RSS run
    runner_check: bool = True        # one `hil run` through hil.runner, for comparison
    campaign_points: int = 24        # experiment_campaign: one_upshift points per executor


FULL = Budget()
QUICK = Budget(plant_repeat=3, inproc_repeat=3, hub_repeat=3, rtt_cycles=800, rtt_repeat=2,
               realtime_s=20.0, rss_sim_s=120.0, rss_hub_sim_s=0.0, runner_check=False,
               campaign_points=12)
TINY = Budget(plant_repeat=1, plant_duration_s=3.0, inproc_repeat=1, inproc_scenario="one_upshift",
              hub_repeat=1, hub_scenario="one_upshift", rtt_cycles=100, rtt_repeat=1,
              realtime_s=3.0, rss_sim_s=20.0, rss_hub_sim_s=0.0, runner_check=False,
              campaign_points=2)


# ----------------------------------------------------------------------- helpers
def _pct(values: list[float], q: float) -> float:
    """q-quantile (0..1) by nearest rank of a non-empty list."""
    s = sorted(values)
    return s[min(len(s) - 1, max(0, int(round(q * (len(s) - 1)))))]


def _stats_ms(values_s: list[float]) -> dict[str, float]:
    if not values_s:
        return {"n": 0, "p50_ms": None, "p99_ms": None, "max_ms": None}
    return {"n": len(values_s), "p50_ms": _pct(values_s, 0.5) * 1e3,
            "p99_ms": _pct(values_s, 0.99) * 1e3, "max_ms": max(values_s) * 1e3}


def _median_block(values: list[float]) -> dict[str, Any]:
    return {"median": statistics.median(values), "min": min(values), "max": max(values),
            "runs": [round(v, 3) for v in values]}


def rss_mb(pid: int | str = "self") -> float | None:
    try:
        for line in open(f"/proc/{pid}/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of a process (Linux /proc)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def cpu_times() -> list[int] | None:
    """The aggregate ``cpu`` line of /proc/stat (user nice system idle iowait irq
    softirq steal ...), in clock ticks."""
    try:
        with open("/proc/stat") as f:
            return [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None


def cpu_share(t0: list[int] | None, t1: list[int] | None) -> dict[str, float] | None:
    """Busy and steal shares [%] of all CPUs between two cpu_times(): steal is time
    the hypervisor gave this VM's vCPUs to someone else."""
    if not t0 or not t1 or len(t0) < 8:
        return None
    d = [b - a for a, b in zip(t0, t1)]
    total = sum(d[:8]) or 1
    return {"busy_pct": round(100.0 * (total - d[3] - d[4]) / total, 1),
            "steal_pct": round(100.0 * d[7] / total, 2)}


def load_avg() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def cpu_snapshot(pids: dict[str, int]) -> dict[str, float | None]:
    return {n: cpu_s(p) for n, p in pids.items()}


def cpu_ms_per_cycle(c0: dict, c1: dict, cycles: int) -> dict[str, float]:
    return {n: (c1[n] - c0[n]) / cycles * 1e3 for n in c0
            if c0.get(n) is not None and c1.get(n) is not None}


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


class Proc:
    """A child process whose output goes to a file; ``wait_line`` polls that file."""

    def __init__(self, argv: list[str], log: Path):
        self.log = log
        self._f = open(log, "w")
        self.p = subprocess.Popen(argv, stdout=self._f, stderr=subprocess.STDOUT,
                                  stdin=subprocess.DEVNULL, env=_child_env(), cwd=str(ROOT))

    @property
    def pid(self) -> int:
        return self.p.pid

    def text(self) -> str:
        try:
            return self.log.read_text(errors="replace")
        except OSError:
            return ""

    def wait_line(self, prefix: str, timeout: float) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for line in self.text().splitlines():
                if line.startswith(prefix):
                    return line
            if self.p.poll() is not None:
                break
            time.sleep(0.02)
        raise RuntimeError(f"{' '.join(self.p.args[:4])}: no '{prefix}' line "
                           f"(exit {self.p.poll()}): {self.text()[-400:]}")

    def wait(self, timeout: float) -> int:
        try:
            return self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise RuntimeError(f"{' '.join(self.p.args[:4])} did not end within {timeout:.0f} s: "
                               f"{self.text()[-400:]}")

    def kill(self) -> None:
        if self.p.poll() is None:
            self.p.terminate()
            try:
                self.p.wait(5)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()
        self._f.close()


def drive_scenario_toml(duration_s: float, period_s: float = 30.0) -> str:
    """A drive for the long runs: launch, full throttle 14 s (ACL upshifts), lift, brake
    to a stop (braking downshifts), repeated every ``period_s``."""
    pedal, brake = [], []
    t = 0.0
    while t < duration_s:
        pedal += [[t, 0.0], [t + 0.5, 0.0], [t + 0.8, 100.0], [t + 14.0, 100.0], [t + 14.3, 0.0]]
        brake += [[t, 0.0], [t + 15.0, 0.0], [t + 15.5, 30.0], [t + period_s - 1.0, 30.0],
                  [t + period_s - 0.7, 0.0]]
        t += period_s
    pts = lambda p: "[" + ", ".join(f"[{a:g}, {b:g}]" for a, b in p) + "]"
    return (f'name = "bench_drive"\n'
            f'description = "tools.bench: launch, full throttle, brake to a stop, every {period_s:g} s"\n'
            f'duration_s = {duration_s:g}\nstrategy = "acl"\n\n[initial]\nspeed_kph = 0.0\ngear = 1\n\n'
            f'[driver]\npedal_pct = {pts(pedal)}\nbrake_bar = {pts(brake)}\ngrade_pct = 0.0\n')


def write_drive_scenario(out: Path, duration_s: float) -> Path:
    path = out / f"bench_drive_{duration_s:g}s.toml"
    path.write_text(drive_scenario_toml(duration_s))
    return path


# ---------------------------------------------------------------- 1. plant alone
def bench_plant_only(b: Budget) -> dict[str, Any]:
    from plant.params import load_vehicle
    from tools.bench_plant import bench_drive
    vehicle = load_vehicle(None)
    rts = [b.plant_duration_s / bench_drive(vehicle, b.plant_duration_s) for _ in range(b.plant_repeat)]
    return {"duration_s": b.plant_duration_s, "step_s": 0.001, **_median_block(rts)}


# -------------------------------------------------------- 2. one process, virtual
def bench_inproc(b: Budget) -> dict[str, Any]:
    """hil.inproc.run on python-can ``virtual`` and on canbus.bus.LocalBus (``bus="local"``),
    interleaved run by run (the same load for both); and whether the two traces are the
    same frame for frame (identifier, bytes, order)."""
    from hil import inproc
    from plant import scenario
    from hil.trace import read_frames
    sc = scenario.load(b.inproc_scenario)
    kinds = ("virtual", "local")
    rts: dict[str, list[float]] = {k: [] for k in kinds}
    per_cycle: dict[str, list[float]] = {k: [] for k in kinds}
    for _ in range(b.inproc_repeat):
        for kind in kinds:
            r = inproc.run(sc, record=False, bus=kind)
            rts[kind].append(r.sim_time_s / r.wall_time_s)
            per_cycle[kind].append(r.wall_time_s / r.cycles)
    with tempfile.TemporaryDirectory() as d:
        traces = {}
        for kind in kinds:
            inproc.run(sc, out=Path(d) / kind, bus=kind)
            traces[kind] = [(fid, data) for _, fid, data in read_frames(Path(d) / kind / "trace.log")]
    res: dict[str, Any] = {"scenario": sc.name, "sim_time_s": sc.duration_s,
                           "trace_identical": traces["virtual"] == traces["local"],
                           "frames_per_run": len(traces["virtual"])}
    for kind in kinds:
        res[kind] = {**_median_block(rts[kind]),
                     "wall_per_cycle_ms": statistics.median(per_cycle[kind]) * 1e3}
    res["local_gain_pct"] = 100.0 * (res["local"]["median"] / res["virtual"]["median"] - 1)
    return res


# ----------------------------------------------------- 3. two processes, the hub
class _shipped_hub:
    """Context: canbus.hub.Hub starts python-can-remote's own server (``python -m
    can_remote``: a deep copy per receiver, no tap), as the hub was before the tap."""

    def __enter__(self):
        import canbus.hub as ch
        self._ch, self._orig = ch, ch.hub_command
        ch.hub_command = lambda port, host="127.0.0.1", python=None, *a, **kw: [
            python or sys.executable, "-m", "can_remote", "-i", "virtual", "-c", "0",
            "-H", host, "-p", str(port)]
        return self

    def __exit__(self, *exc):
        self._ch.hub_command = self._orig


def _hub_lockstep_once(scenario: str, out: Path, recorder: str | None = "tap",
                       server: str = "hubserver") -> dict[str, Any]:
    """``python -m tcu`` and ``python -m plant`` over a fresh hub, as ``hil run`` starts
    them (TCU first, its ready line, then the plant). Loop time = the plant's "done: X s
    simulated in Y s wall". ``recorder``: "tap" (the hub writes trace.log itself, as the
    runner records now), "client" (the runner's Recorder as a third hub client, as the
    runner recorded before), None (no trace). ``server``: "hubserver" (canbus.hubserver,
    the relay), "hubserver-threaded" (python-can-remote's server in it, one message for all
    receivers), "hubserver-deepcopy" (that with python-can's copy per receiver),
    "can_remote" (python-can-remote's own server; no tap: use "client")."""
    import re

    from canbus.hub import Hub
    from plant import scenario as scn
    from hil.runner import Recorder
    from hil.trace import TraceWriter
    from canbus.bus import open_bus
    from tcu.__main__ import READY_LINE
    if server == "can_remote" and recorder == "tap":
        raise ValueError("python-can-remote's own server has no tap")
    out.mkdir(parents=True, exist_ok=True)
    procs: list[Proc] = []
    client = None
    ctx = _shipped_hub() if server == "can_remote" else contextlib.nullcontext()
    with ctx, Hub(log_path=out / "hub.log", trace_path=out / "trace.log" if recorder == "tap" else None,
                  deepcopy=server == "hubserver-deepcopy", threaded=server == "hubserver-threaded") as hub:
        try:
            if recorder == "client":
                client = Recorder(open_bus("remote", hub.url), TraceWriter(out / "trace.log", channel="hub0"))
                client.start()
            bus_args = ["--interface", "remote", "--channel", hub.url]
            tcu = Proc([sys.executable, "-m", "tcu", *bus_args], out / "tcu.log")
            procs.append(tcu)
            tcu.wait_line(READY_LINE, 60)
            plant = Proc([sys.executable, "-m", "plant", *bus_args, "--scenario", str(scn.resolve(scenario)),
                          "--out", str(out), "--quiet"], out / "plant.log")
            procs.append(plant)
            pids = {"hub": hub.process.pid, "tcu": tcu.pid, "plant": plant.pid}
            if client is not None:
                pids["runner_recorder"] = os.getpid()
            # CPU of the loop alone: from the plant's "scenario ..." line (bus open, loop
            # next) to its "done:" line (polled every 20 ms)
            plant.wait_line("plant: scenario", 120)
            c0 = cpu_snapshot(pids)
            line = plant.wait_line("plant: done:", 600)
            c1 = cpu_snapshot(pids)
            rc_p = plant.wait(60)
            rc_t = tcu.wait(30)
        finally:
            for p in procs:
                p.kill()
            if client is not None:
                client.stop(0.3)
                client.bus.shutdown()
    m = re.search(r"done: ([\d.]+) s simulated in ([\d.]+) s wall", line)
    sim, wall = float(m.group(1)), float(m.group(2))
    cycles = int(round(sim / CYCLE_S)) + 1
    cpu = cpu_ms_per_cycle(c0, c1, cycles)
    res = {"sim_time_s": sim, "loop_wall_s": wall, "rt": sim / wall, "exit_codes": [rc_p, rc_t],
           "cpu_ms_per_cycle": cpu, "recorder": recorder, "server": server}
    if recorder is not None:
        with open(out / "trace.log", "rb") as f:
            res["frames_recorded"] = sum(1 for _ in f)
    return res


def bench_hub(b: Budget, out: Path) -> dict[str, Any]:
    res: dict[str, Any] = {"scenario": b.hub_scenario}
    all_runs: dict[bool, list[dict]] = {True: [], False: []}
    for i in range(b.hub_repeat):                 # interleaved: both see the same load
        for record in (True, False):
            all_runs[record].append(_hub_lockstep_once(
                b.hub_scenario, out / f"hub_{'rec' if record else 'norec'}_{i}", "tap" if record else None))
    for record in (True, False):
        runs = all_runs[record]
        key = "with_recorder" if record else "without_recorder"
        cpu = {k: statistics.median(r["cpu_ms_per_cycle"].get(k, 0.0) for r in runs)
               for k in runs[0]["cpu_ms_per_cycle"]}
        res[key] = {**_median_block([r["rt"] for r in runs]),
                    "wall_per_cycle_ms": statistics.median(r["loop_wall_s"] / (r["sim_time_s"] / CYCLE_S + 1)
                                                           for r in runs) * 1e3,
                    "cpu_ms_per_cycle": cpu, "exit_codes": [r["exit_codes"] for r in runs]}
    return res


def bench_runner_check(b: Budget, out: Path) -> dict[str, Any]:
    """One `python -m hil run --transport hub` through hil.runner, for comparison."""
    from hil import runner
    r = runner.run(runner.RunOptions(scenario=b.hub_scenario, transport="hub", quiet=True,
                                     out=str(out / "runner")))
    rep = r.report or {}
    loop = rep.get("loop_wall_time_s")
    return {"code": r.code, "sim_time_s": rep.get("sim_time_s"), "loop_wall_time_s": loop,
            "wall_time_s": rep.get("wall_time_s"),
            "rt": (rep["sim_time_s"] / loop) if loop else None}


# ----------------------------------------------- 4. the lockstep protocol's cost
def _probe_frames():
    """One cycle's frames with mid-range values: plant's (ECU_Engine2 every 2nd cycle)
    and the TCU's three answers."""
    from tools.bench_codec import typical_values
    from dbc.codec import Codec
    c = Codec()
    tv = typical_values(c)
    plant = [c.encode(n, tv[n]) for n in PLANT_FRAMES]
    tcu = [c.encode(n, tv[n]) for n in TCU_FRAMES]
    return plant, tcu


def _cycle_frames(plant, k: int):
    return plant if k % 2 == 0 else [plant[0]] + plant[2:]


def _bus_factory(kind: str):
    import can

    from canbus.bus import LocalBus
    if kind == "local":
        return lambda ch: LocalBus(ch)
    return lambda ch: can.Bus(interface="virtual", channel=ch)


def rtt_virtual(cycles: int, recorder: bool, kind: str = "virtual") -> dict[str, Any]:
    """The protocol in one thread (as hil.inproc pumps it) on python-can ``virtual`` or
    on canbus.bus.LocalBus (``kind="local"``)."""
    import uuid
    plant_frames, tcu_frames = _probe_frames()
    ch = f"bench-rtt-{uuid.uuid4().hex[:8]}"
    make = _bus_factory(kind)
    a, b = make(ch), make(ch)
    r = make(ch) if recorder else None
    times = []
    try:
        for k in range(cycles):
            t0 = time.perf_counter()
            for f in _cycle_frames(plant_frames, k):
                a.send(f)
            m = b.recv(0)
            while m is not None:
                if m.arbitration_id == 0x010:
                    for f in tcu_frames:
                        b.send(f)
                m = b.recv(0)
            got = 0
            while got < 3:
                if a.recv(1.0) is None:
                    raise RuntimeError("virtual bus lost a frame")
                got += 1
            if r is not None:
                while r.recv(0) is not None:
                    pass
            times.append(time.perf_counter() - t0)
    finally:
        for x in (a, b, r):
            if x is not None:
                x.shutdown()
    return {"frames_per_cycle": 5.5 + 1 + 3, **_stats_ms(times),
            "limit_rt": CYCLE_S / statistics.median(times)}


def rtt_hub(cycles: int, recorder: bool, out: Path, client: bool = False) -> dict[str, Any]:
    """The protocol over a fresh hub: this process plays the plant (sends one cycle's
    frames, waits for three answers), a child the TCU (answers each HIL_Sync with three
    frames); with ``recorder`` the hub's tap writes the trace (as the runner records), or
    with ``client`` too a second child receives everything (the recorder as a client)."""
    import can

    from canbus.bus import open_bus
    from canbus.hub import Hub
    plant_frames, _ = _probe_frames()
    out.mkdir(parents=True, exist_ok=True)
    procs: list[Proc] = []
    tap = out / "trace.log" if recorder and not client else None
    with Hub(log_path=out / "hub.log", trace_path=tap) as hub:
        try:
            echo = Proc([sys.executable, "-m", "tools.bench", "--child", "echo", "--channel", hub.url],
                        out / "echo.log")
            procs.append(echo)
            echo.wait_line("ready", 60)
            if recorder and client:
                sink = Proc([sys.executable, "-m", "tools.bench", "--child", "sink", "--channel", hub.url],
                            out / "sink.log")
                procs.append(sink)
                sink.wait_line("ready", 60)
            bus = open_bus("remote", hub.url)
            for k in range(20):                       # warm-up, not timed
                _rtt_cycle(bus, plant_frames, k)
            pids = {"hub": hub.process.pid, "plant_probe": os.getpid(), "tcu_echo": echo.pid}
            if recorder and client:
                pids["recorder_sink"] = procs[1].pid
            c0 = cpu_snapshot(pids)
            times = []
            t_start = time.perf_counter()
            for k in range(cycles):
                t0 = time.perf_counter()
                _rtt_cycle(bus, plant_frames, k)
                times.append(time.perf_counter() - t0)
            wall = time.perf_counter() - t_start
            c1 = cpu_snapshot(pids)
            bus.send(can.Message(arbitration_id=0x010, is_extended_id=False,
                                 data=bytes(7) + bytes([STOP_BYTE])))
            for p in procs:
                p.wait(20)
            bus.shutdown()
        finally:
            for p in procs:
                p.kill()
    cpu = cpu_ms_per_cycle(c0, c1, cycles)
    fpc = 5.5 + 1 + 3
    relayed = fpc * (2 if recorder and client else 1)
    return {"frames_per_cycle": fpc, "frames_relayed_per_cycle": relayed, **_stats_ms(times),
            "wall_per_cycle_ms": wall / cycles * 1e3, "limit_rt": CYCLE_S / statistics.median(times),
            "cpu_ms_per_cycle": cpu,
            "hub_cpu_us_per_frame_in": cpu.get("hub", 0.0) * 1e3 / fpc,
            "hub_busy_pct": 100.0 * cpu.get("hub", 0.0) * cycles / 1e3 / wall}


def _rtt_cycle(bus, plant_frames, k: int) -> None:
    from canbus.bus import send_all
    send_all(bus, _cycle_frames(plant_frames, k))     # in one write, as the plant's loop sends
    got = 0
    while got < 3:
        m = bus.recv(2.0)
        if m is None:
            raise RuntimeError("round-trip probe: the echo did not answer within 2 s")
        if m.arbitration_id in (0x0A0, 0x0A8, 0x200):
            got += 1


def bench_round_trip(b: Budget, out: Path) -> dict[str, Any]:
    res: dict[str, Any] = {}
    for name, fn in (("virtual", lambda rec, i: rtt_virtual(b.rtt_cycles, rec)),
                     ("local", lambda rec, i: rtt_virtual(b.rtt_cycles, rec, "local")),
                     ("hub", lambda rec, i: rtt_hub(b.rtt_cycles, rec, out / f"rtt_{'rec' if rec else 'norec'}_{i}"))):
        runs: dict[bool, list[dict]] = {False: [], True: []}
        for i in range(b.rtt_repeat):             # interleaved: both see the same load
            for rec in (False, True):
                runs[rec].append(fn(rec, i))
        for rec in (False, True):
            mid = sorted(runs[rec], key=lambda r: r["p50_ms"])[len(runs[rec]) // 2]    # the median run
            mid["runs_p50_ms"] = [round(r["p50_ms"], 4) for r in runs[rec]]
            res[f"{name}_{'with' if rec else 'without'}_recorder"] = mid
    return res


# --------------------------------------------------- 5. real time over the hub
def _child_rt_tcu(channel: str, timing_out: str, fifo: bool = False) -> int:
    from canbus.bus import open_bus
    from tcu.node import RealtimeTcu, TcuNode
    if fifo:        # experiment: the TCU process at real-time priority (SCHED_FIFO 10)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    node = TcuNode(None)
    bus = open_bus("remote", channel)
    clock = time.monotonic
    steps: list[float] = []
    rx: list[tuple] = []
    tx: list[tuple] = []
    step, receive, send = node.step, node.receive, bus.send

    def timed_step(now, k):
        steps.append(now)
        return step(now, k)

    def timed_receive(msg, now, **kw):
        rx.append((now, msg.arbitration_id))
        return receive(msg, now, **kw)

    def timed_send(msg, timeout=None):
        tx.append((clock(), msg.arbitration_id))
        return send(msg, timeout)

    node.step, node.receive, bus.send = timed_step, timed_receive, timed_send
    loop = RealtimeTcu(node, bus)
    print("ready", flush=True)
    try:
        loop.run()
    finally:
        bus.shutdown()
    Path(timing_out).write_text(json.dumps({
        "steps": steps, "rx": rx, "tx": tx, "overruns": loop.overruns, "max_late_s": loop.max_late_s,
        "failures": {n: {str(r): c for r, c in d.items()} for n, d in node.codec.failures.items()}}))
    print(f"done: {len(steps)} steps, {loop.overruns} overruns", flush=True)
    return 0


def _child_rt_plant(channel: str, scenario: str, timing_out: str, fifo: bool = False) -> int:
    from plant import scenario as scn
    from canbus.bus import open_bus
    from plant import restbus
    if fifo:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    node = restbus.PlantNode(scn.load(scenario), runmode=RunMode.REALTIME)
    bus = open_bus("remote", channel)
    clock = time.monotonic
    cycles: list[float] = []
    rx: list[tuple] = []
    tx: list[tuple] = []
    frames, receive, send = node.frames, node.receive, bus.send

    def timed_frames(k):
        cycles.append(clock())
        return frames(k)

    def timed_receive(msg, now, **kw):
        rx.append((now, msg.arbitration_id))
        return receive(msg, now, **kw)

    def timed_send(msg, timeout=None):
        tx.append((clock(), msg.arbitration_id))
        return send(msg, timeout)

    node.frames, node.receive, bus.send = timed_frames, timed_receive, timed_send
    loop = restbus.RealtimePlant(node, bus)
    print("ready", flush=True)
    try:
        loop.run()
    finally:
        bus.shutdown()
    Path(timing_out).write_text(json.dumps({
        "cycles": cycles, "rx": rx, "tx": tx, "overruns": loop.overruns, "max_late_s": loop.max_late_s,
        "failures": {n: {str(r): c for r, c in d.items()} for n, d in node.codec.failures.items()}}))
    print(f"done: {len(cycles)} cycles, {loop.overruns} overruns", flush=True)
    return 0


def _child_timer(seconds: float, timing_out: str, fifo: bool) -> int:
    """The floor of this machine's timer: a loop that does nothing but wait (select) for
    absolute 10 ms deadlines, as RealtimeTcu waits, and notes when it woke up."""
    import select
    if fifo:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    clock = time.monotonic
    t0 = clock()
    wakes = []
    for i in range(int(seconds / CYCLE_S)):
        deadline = t0 + i * CYCLE_S
        while True:
            now = clock()
            if now >= deadline:
                break
            select.select([], [], [], deadline - now)
        wakes.append(clock())
    Path(timing_out).write_text(json.dumps({"steps": wakes}))
    return 0


def bench_timer_floor(seconds: float, out: Path) -> dict[str, Any]:
    """Wake-up jitter of a bare 10 ms loop, at normal and at SCHED_FIFO priority, in a
    child process each: what the machine allows the TCU's loop at best."""
    out.mkdir(parents=True, exist_ok=True)
    res: dict[str, Any] = {"duration_s": seconds}
    for fifo in (False, True):
        f = out / f"timer_{'fifo' if fifo else 'normal'}.json"
        p = Proc([sys.executable, "-m", "tools.bench", "--child", "timer", "--seconds", str(seconds),
                  "--timing-out", str(f), *(["--fifo"] if fifo else [])], out / f"timer_{fifo}.log")
        p.wait(seconds + 60)
        p.kill()
        steps = json.loads(f.read_text())["steps"]
        periods = [b_ - a for a, b_ in itertools.pairwise(steps)]
        res["fifo" if fifo else "normal"] = {
            "period_dev": _stats_ms([abs(x - CYCLE_S) for x in periods]),
            "lateness": _stats_ms([s_ - (steps[0] + i * CYCLE_S) for i, s_ in enumerate(steps)]),
            "late_over_1ms": sum(1 for i, s_ in enumerate(steps) if s_ - (steps[0] + i * CYCLE_S) > 1e-3)}
    res["steal_note"] = "a Firecracker micro-VM: host-side descheduling shows as late wake-ups at any priority"
    return res


def _late_frames(tx: list, rx: list, cycle_of: dict[int, float]) -> dict[str, Any]:
    """Match the n-th frame of each identifier sent to the n-th received (the hub keeps
    each sender's order) and count those that arrived more than one period of their
    message after they were sent (by then the next one is due: data a cycle old).

    ``not_received``: frames sent before the last one the receiver got (in the sender's
    order: the hub relays a sender's frames in order, so each of them reached it first)
    that it never got; ``tail``: those sent after it, which the receiver's end may have
    cut off (the last answers after STOP), judged by the order of the frames, not by a
    time, so a late end on a loaded machine counts nothing."""
    sent: dict[int, list[int]] = {}
    got: dict[int, list[float]] = {}
    for i, (t, fid) in enumerate(tx):
        if fid in cycle_of:
            sent.setdefault(fid, []).append(i)
    for t, fid in rx:
        got.setdefault(fid, []).append(t)
    last = max((idx[len(got[fid]) - 1] for fid, idx in sent.items() if got.get(fid)), default=-1)
    lat, late, lost, tail = [], 0, 0, 0
    for fid, idx in sent.items():
        rs = got.get(fid, [])
        due = sum(1 for i in idx if i <= last)
        lost += max(0, due - len(rs))
        tail += len(idx) - due
        for i, b in zip(idx, rs):
            d = b - tx[i][0]
            lat.append(d)
            if d > cycle_of[fid]:
                late += 1
    return {"frames": len(lat), "late": late, "not_received": lost, "tail": tail, "latency": _stats_ms(lat)}


def bench_realtime(b: Budget, out: Path, fifo: str = "") -> dict[str, Any]:
    """``fifo``: "" (normal scheduling, the bench proper), "tcu" (the TCU process at
    SCHED_FIFO 10) or "all" (TCU, plant and hub at SCHED_FIFO 10)."""
    from dbc.codec import Codec
    from canbus.hub import Hub
    out.mkdir(parents=True, exist_ok=True)
    sc_path = write_drive_scenario(out, b.realtime_s)
    procs: list[Proc] = []
    t_tcu, t_plant = out / "timing_tcu.json", out / "timing_plant.json"
    # the trace as the runner records it: by the hub's tap
    with Hub(log_path=out / "hub.log", trace_path=out / "trace.log") as hub:
        if fifo == "all":      # before any client connects: the hub's threads inherit it
            os.sched_setscheduler(hub.process.pid, os.SCHED_FIFO, os.sched_param(10))
        try:
            tcu = Proc([sys.executable, "-m", "tools.bench", "--child", "rt-tcu", "--channel", hub.url,
                        "--timing-out", str(t_tcu), *(["--fifo"] if fifo else [])], out / "tcu.log")
            procs.append(tcu)
            tcu.wait_line("ready", 60)
            plant = Proc([sys.executable, "-m", "tools.bench", "--child", "rt-plant", "--channel", hub.url,
                          "--scenario", str(sc_path), "--timing-out", str(t_plant),
                          *(["--fifo"] if fifo == "all" else [])], out / "plant.log")
            procs.append(plant)
            plant.wait_line("ready", 60)
            rc_p = plant.wait(b.realtime_s + 120)
            rc_t = tcu.wait(30)
        finally:
            for p in procs:
                p.kill()
    with open(out / "trace.log", "rb") as f:
        frames_recorded = sum(1 for _ in f)
    T = json.loads(t_tcu.read_text())
    P = json.loads(t_plant.read_text())
    steps = T["steps"]
    periods = [b_ - a for a, b_ in itertools.pairwise(steps)]
    dev = [abs(p - CYCLE_S) for p in periods]
    late = [s - (steps[0] + i * CYCLE_S) for i, s in enumerate(steps)]
    pc = P["cycles"]
    p_late = [s - (pc[0] + i * CYCLE_S) for i, s in enumerate(pc)]
    codec = Codec()
    cycle_of = {codec.frame_id(n): codec.cycle_time(n) for n in codec.messages}
    return {
        "duration_s": b.realtime_s, "sched_fifo": fifo or "none", "exit_codes": [rc_p, rc_t],
        "tcu_cycles": len(steps),
        "tcu_period_dev": _stats_ms(dev),
        "tcu_period_ms": {"min": min(periods) * 1e3, "max": max(periods) * 1e3,
                          "mean": statistics.fmean(periods) * 1e3},
        "tcu_lateness": _stats_ms(late), "tcu_overruns": T["overruns"],
        "tcu_max_late_ms": T["max_late_s"] * 1e3,
        "plant_lateness": _stats_ms(p_late), "plant_overruns": P["overruns"],
        "plant_max_late_ms": P["max_late_s"] * 1e3,
        "frames_plant_to_tcu": _late_frames(P["tx"], T["rx"], cycle_of),
        "frames_tcu_to_plant": _late_frames(T["tx"], P["rx"], cycle_of),
        "codec_failures": {"tcu": T["failures"], "plant": P["failures"]},
        "trace": str(out / "trace.log"), "frames_recorded": frames_recorded,
    }


# ------------------------------------------------------------------- 6. bus load
def _crc15(bits: list[int]) -> int:
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


def exact_frame_bits(arbitration_id: int, data: bytes) -> int:
    """Bits on the wire of a classic CAN base frame with these bytes, stuff bits
    counted exactly (SOF to CRC), plus CRC delimiter, ACK, EOF and 3-bit interframe."""
    bits = [0]                                                   # SOF
    bits += [(arbitration_id >> (10 - i)) & 1 for i in range(11)]
    bits += [0, 0, 0]                                            # RTR, IDE, r0
    dlc = len(data)
    bits += [(dlc >> (3 - i)) & 1 for i in range(4)]
    for byte in data:
        bits += [(byte >> (7 - i)) & 1 for i in range(8)]
    crc = _crc15(bits)
    bits += [(crc >> (14 - i)) & 1 for i in range(15)]
    stuffed, run, last = 0, 0, None
    for b in bits:
        if b == last:
            run += 1
        else:
            run, last = 1, b
        if run == 5:
            stuffed += 1
            run, last = 1, 1 - b                                 # the stuff bit starts a run
    return len(bits) + stuffed + 13


def busload_from_trace(trace: str | Path, bitrate: int = 500_000) -> dict[str, Any]:
    """Measured load of a real-time trace: the frames between the first and the last
    HIL_Sync of the run, over that span (hub timestamps)."""
    from hil.trace import read_frames
    from tools.busload import bus_load, frame_bits
    frames = list(read_frames(trace))
    syncs = [i for i, (_, fid, d) in enumerate(frames) if fid == 0x010 and len(d) > 1 and (d[1] >> 6) & 3 != 2]
    rows, computed = bus_load(None, bitrate)
    if len(syncs) < 3:
        return {"computed_pct": computed, "measured_pct": None, "frames": len(frames)}
    i0, i1 = syncs[0], syncs[-1]
    # whole cycles: the frames after the first HIL_Sync up to and including the last one
    window = frames[i0 + 1:i1 + 1]
    span = frames[i1][0] - frames[i0][0]
    worst = sum(frame_bits(len(d)) for _, _, d in window)
    exact = sum(exact_frame_bits(fid, d) for _, fid, d in window)
    counts: dict[int, int] = {}
    for _, fid, _ in window:
        counts[fid] = counts.get(fid, 0) + 1
    per_msg = {r.name: {"dbc_per_s": 1000.0 / r.cycle_ms, "measured_per_s": counts.get(r.frame_id, 0) / span}
               for r in rows}
    measured = 100.0 * worst / span / bitrate
    return {"computed_pct": computed, "measured_pct": measured,
            "measured_exact_stuffing_pct": 100.0 * exact / span / bitrate,
            "diff_pct_points": measured - computed, "span_s": span, "frames": len(window),
            "frames_per_s": len(window) / span, "per_message": per_msg, "bitrate": bitrate,
            "bit_model": "worst-case stuffing (tools.busload.frame_bits) for measured_pct and "
                         "computed_pct; measured_exact_stuffing_pct counts the stuff bits of the "
                         "frames actually seen"}


# ------------------------------------------------------------------------- 7. RSS
def bench_rss(b: Budget, out: Path) -> dict[str, Any]:
    """A long lockstep run in this process (both nodes, the codec, the virtual bus, the
    truth files written as in a real run): RSS sampled every 10 simulated seconds."""
    import gc

    from hil import inproc

    from plant import scenario
    sc = scenario.load(write_drive_scenario(out, b.rss_sim_s))
    samples: list[tuple[float, float]] = []

    def progress(k, plant):
        if k % 1000 == 0:
            samples.append((plant.t, rss_mb()))

    gc.collect()
    # as a real run: plant.csv and events.json written (no trace: that is the recorder's)
    r = inproc.run(sc, record=False, progress=progress, out=out / "rss_inproc")
    samples.append((r.sim_time_s, rss_mb()))
    start = next((m for t, m in samples if t >= 10.0), samples[0][1])     # after 10 s warm-up
    end = samples[-1][1]
    truth = getattr(r.plant, "truth", None)
    return {"sim_time_s": r.sim_time_s, "wall_s": r.wall_time_s, "rt": r.sim_time_s / r.wall_time_s,
            "rss_mb_at_0s": samples[0][1], "rss_mb_start": start, "rss_mb_end": end,
            "growth_pct": 100.0 * (end - start) / start,
            "growth_kb_per_sim_min": (end - start) * 1024.0 / max(1e-9, (r.sim_time_s - 10.0) / 60.0),
            "truth_rows_in_memory": len(truth) if truth is not None else None,
            "samples": [(round(t, 1), round(m, 2)) for t, m in samples]}


def bench_rss_hub(b: Budget, out: Path) -> dict[str, Any]:
    """The same over the hub, two processes (no recorder): RSS of plant and TCU."""
    from canbus.hub import Hub
    from tcu.__main__ import READY_LINE
    out.mkdir(parents=True, exist_ok=True)
    sc_path = write_drive_scenario(out, b.rss_hub_sim_s)
    samples: dict[str, list[tuple[float, float]]] = {"plant": [], "tcu": []}
    procs: list[Proc] = []
    with Hub(log_path=out / "hub.log") as hub:
        try:
            bus_args = ["--interface", "remote", "--channel", hub.url]
            tcu = Proc([sys.executable, "-m", "tcu", *bus_args], out / "tcu.log")
            procs.append(tcu)
            tcu.wait_line(READY_LINE, 60)
            plant = Proc([sys.executable, "-m", "plant", *bus_args, "--scenario", str(sc_path), "--quiet",
                          "--out", str(out)], out / "plant.log")
            procs.append(plant)
            t0 = time.monotonic()
            while plant.p.poll() is None:
                for name, p in (("plant", plant), ("tcu", tcu)):
                    m = rss_mb(p.pid)
                    if m is not None:
                        samples[name].append((time.monotonic() - t0, m))
                time.sleep(1.0)
            plant.wait(60)
            tcu.wait(30)
        finally:
            for p in procs:
                p.kill()
    res = {"sim_time_s": b.rss_hub_sim_s, "wall_s": time.monotonic() - t0}
    for name, s in samples.items():
        if len(s) >= 3:
            start = next((m for t, m in s if t >= 3.0), s[0][1])
            res[name] = {"rss_mb_start": start, "rss_mb_end": s[-1][1],
                         "growth_pct": 100.0 * (s[-1][1] - start) / start}
    return res


# ------------------------------------------------------------------------ driver
def machine() -> dict[str, Any]:
    info = {"nproc": os.cpu_count(), "python": sys.version.split()[0], "platform": platform.platform(),
            "load_avg_start": load_avg()}
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                info["cpu"] = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        import can
        import can_remote
        info["python_can"] = can.__version__
        info["python_can_remote"] = getattr(can_remote, "__version__", None)
    except ImportError:
        pass
    return info


def run_bench(budget: Budget, out: Path, only: set[str] | None = None,
              say=print, experiments: bool = False) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="bench-", dir=str(out)))
    res: dict[str, Any] = {"machine": machine(), "budget": asdict(budget), "goals": GOALS}
    t_all = time.monotonic()
    c_all = cpu_times()
    steps = [
        ("plant_only", lambda: bench_plant_only(budget)),
        ("lockstep_inproc", lambda: bench_inproc(budget)),
        ("lockstep_hub", lambda: bench_hub(budget, work)),
        ("round_trip", lambda: bench_round_trip(budget, work)),
        ("timer_floor", lambda: bench_timer_floor(max(3.0, budget.realtime_s / 3), work / "timer")),
        ("realtime", lambda: bench_realtime(budget, work / "realtime")),
        ("rss", lambda: bench_rss(budget, work)),
    ]
    if budget.rss_hub_sim_s > 0:
        steps.append(("rss_hub", lambda: bench_rss_hub(budget, work / "rss_hub")))
    if budget.runner_check:
        steps.append(("runner_check", lambda: bench_runner_check(budget, work)))
    if experiments or (only and "experiment_campaign" in only):
        steps.append(("experiment_campaign", lambda: bench_campaign(budget, work / "campaign")))
    if experiments:
        steps.append(("experiment_realtime_fifo_tcu",
                      lambda: bench_realtime(budget, work / "realtime_fifo_tcu", fifo="tcu")))
        steps.append(("experiment_realtime_fifo_all",
                      lambda: bench_realtime(budget, work / "realtime_fifo_all", fifo="all")))
        steps.append(("experiment_hub_ab", lambda: bench_hub_ab(budget, work)))
    for name, fn in steps:
        if only and name not in only:
            continue
        t0 = time.monotonic()
        la = load_avg()
        c0 = cpu_times()
        say(f"bench: {name} ...")
        res[name] = fn()
        res[name]["bench_wall_s"] = round(time.monotonic() - t0, 2)
        res[name]["load_avg_before"] = la
        res[name]["cpu_during"] = cpu_share(c0, cpu_times())
    if "realtime" in res:
        res["busload"] = busload_from_trace(res["realtime"]["trace"])
    res["machine"]["load_avg_end"] = load_avg()
    res["machine"]["cpu_during_bench"] = cpu_share(c_all, cpu_times())
    res["bench_wall_s"] = round(time.monotonic() - t_all, 1)
    res["summary"] = summary(res)
    res["work_dir"] = str(work)
    (out / "bench.json").write_text(json.dumps(res, indent=1) + "\n")
    (out / "bench.md").write_text(format_markdown(res))
    return res


def bench_campaign(b: Budget, out: Path) -> dict[str, Any]:
    """EXPERIMENT: the same campaign of ``b.campaign_points`` one_upshift points (3 s
    simulated each) serially in this process, on a 2-process pool and on a 2-worker dask
    LocalCluster (hil.campaign.execute, one code path); every point's result compared
    across the three. The pool's and the cluster's start are timed apart; each executor
    gets a warm-up point first (imports) that is not counted."""
    from hil import campaign as cp
    n = b.campaign_points
    kp = [round(1.0 + 8.0 * i / max(n - 1, 1), 4) for i in range(n)]
    spec = out / "bench_campaign.toml"
    out.mkdir(parents=True, exist_ok=True)
    spec.write_text('name = "bench"\nscenarios = ["one_upshift"]\nkeep_runs = "none"\n[grid]\n'
                    f'"calibration.sync.kp" = {kp}\n')
    camp = cp.load(spec)
    p0 = camp.points[0]
    sim_s = 3.0
    res: dict[str, Any] = {"points": n, "scenario": "one_upshift", "sim_s_per_point": sim_s}

    def warm(workers: int) -> cp.Campaign:
        # as many points as workers, submitted together: each worker takes one and imports
        return cp.Campaign(name="warm", source=spec, axes=[], plot_axes=("scenario", None), keep_runs="none",
                           points=[cp.Point(p0.scenario, p0.vehicle, p0.calibration,
                                            (("sync.kp", 4.5 + 0.01 * i),)) for i in range(workers)])

    def cpu(pids: list[int]) -> float:
        return sum(cpu_s(p) or 0.0 for p in pids)

    def timed(name: str, ex, workers: int, pids) -> list[dict]:
        cp.execute(warm(workers), out / f"{name}_warm", ex, n_workers=workers)
        ps = pids()
        c0, t0 = cpu(ps), time.monotonic()
        o = cp.execute(camp, out / name, ex, n_workers=workers)
        wall = time.monotonic() - t0
        c = cpu(ps) - c0
        res[name] = {"wall_s": round(wall, 2), "points_per_hour": round(n / wall * 3600.0, 0),
                     "wall_per_point_s": round(wall / n, 3), "workers": workers,
                     # CPU of the processes that ran the points: what a point costs when the
                     # machine is shared (the wall time then says more about the others)
                     "cpu_per_point_s": round(c / n, 3), "processes": len(ps),
                     "failed_points": sum(r.get("code") != 0 for r in o.records)}
        return o.records

    serial = timed("serial", cp.SerialExecutor(), 1, lambda: [os.getpid()])
    t0 = time.monotonic()
    with cp.make_executor(2) as (ex, w):
        res["pool_start_s"] = round(time.monotonic() - t0, 2)
        pooled = timed("pool", ex, w, lambda: [os.getpid(), *ex._processes])   # the pool's workers
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        dasked = None
        res["dask"] = None
    else:
        t0 = time.monotonic()
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                          host="127.0.0.1") as cluster, Client(cluster) as client:
            res["dask_start_s"] = round(time.monotonic() - t0, 2)
            dasked = timed("dask", client.get_executor(pure=False), 2,
                           lambda: [os.getpid(), *client.run(os.getpid).values()])
    same = [cp.comparable(a) == cp.comparable(b2) for a, b2 in zip(serial, pooled)]
    if dasked is not None:
        same += [cp.comparable(a) == cp.comparable(b2) for a, b2 in zip(serial, dasked)]
    res["identical_results"] = all(same) and len(serial) == len(pooled) == n
    s_rate, p_rate = res["serial"]["points_per_hour"], res["pool"]["points_per_hour"]
    res["parallel_efficiency_2"] = round(p_rate / (2 * s_rate), 3)
    # the same from CPU time: serial CPU per point over the pool's (its overhead alone)
    res["parallel_efficiency_2_cpu"] = round(res["serial"]["cpu_per_point_s"] /
                                             max(res["pool"]["cpu_per_point_s"], 1e-9), 3)
    if res.get("dask"):
        # a worker's time per point on dask minus on the pool: what dask adds to a point
        res["dask_overhead_per_point_s"] = round(
            (res["dask"]["wall_s"] - res["pool"]["wall_s"]) * 2 / n, 3)
        res["dask_overhead_cpu_per_point_s"] = round(
            res["dask"]["cpu_per_point_s"] - res["pool"]["cpu_per_point_s"], 3)
    for name in ("serial", "pool", "dask"):
        if res.get(name):
            res[f"campaign_1000_wall_min_{name}"] = round(1000 * res[name]["wall_per_point_s"] / 60.0, 1)
    return res


def summary(res: dict[str, Any]) -> dict[str, Any]:
    """The headline values (the README's Performance table), flat."""
    s: dict[str, Any] = {}
    if "plant_only" in res:
        s["plant_only_rt"] = res["plant_only"]["median"]
    if "lockstep_inproc" in res:
        s["lockstep_inproc_rt"] = res["lockstep_inproc"]["virtual"]["median"]
        s["lockstep_inproc_local_rt"] = res["lockstep_inproc"]["local"]["median"]
    if "lockstep_hub" in res:
        s["lockstep_hub_rt"] = res["lockstep_hub"]["with_recorder"]["median"]
        s["lockstep_hub_norec_rt"] = res["lockstep_hub"]["without_recorder"]["median"]
    if "round_trip" in res:
        rt = {k: v for k, v in res["round_trip"].items() if isinstance(v, dict) and "limit_rt" in v}
        s["round_trip_ms"] = {k: v["p50_ms"] for k, v in rt.items()}
        s["round_trip_limit_rt"] = {k: v["limit_rt"] for k, v in rt.items()}
        if "lockstep_hub" in res:
            s["lockstep_hub_fraction_of_limit"] = (s["lockstep_hub_rt"] /
                                                   rt["hub_with_recorder"]["limit_rt"])
            s["lockstep_hub_norec_fraction_of_limit"] = (s["lockstep_hub_norec_rt"] /
                                                         rt["hub_without_recorder"]["limit_rt"])
        if "lockstep_inproc" in res:
            s["lockstep_inproc_fraction_of_limit"] = (s["lockstep_inproc_rt"] /
                                                      rt["virtual_without_recorder"]["limit_rt"])
            s["lockstep_inproc_local_fraction_of_limit"] = (s["lockstep_inproc_local_rt"] /
                                                            rt["local_without_recorder"]["limit_rt"])
    if "realtime" in res:
        r = res["realtime"]
        s["realtime_jitter_ms"] = {"p50": r["tcu_period_dev"]["p50_ms"], "p99": r["tcu_period_dev"]["p99_ms"],
                                   "max": r["tcu_period_dev"]["max_ms"], "overruns": r["tcu_overruns"],
                                   "late_frames": (r["frames_plant_to_tcu"]["late"] +
                                                   r["frames_tcu_to_plant"]["late"]),
                                   "duration_s": r["duration_s"]}
    if "busload" in res:
        bl = res["busload"]
        s["busload_pct"] = {"measured": bl["measured_pct"], "computed": bl["computed_pct"],
                            "measured_exact_stuffing": bl.get("measured_exact_stuffing_pct")}
    if "timer_floor" in res:
        s["timer_floor_ms"] = {k: {"p99": res["timer_floor"][k]["period_dev"]["p99_ms"],
                                   "max": res["timer_floor"][k]["period_dev"]["max_ms"]}
                               for k in ("normal", "fifo")}
    for key in ("experiment_realtime_fifo_tcu", "experiment_realtime_fifo_all"):
        if key in res:
            r = res[key]
            s[key] = {"p50": r["tcu_period_dev"]["p50_ms"], "p99": r["tcu_period_dev"]["p99_ms"],
                      "max": r["tcu_period_dev"]["max_ms"], "overruns": r["tcu_overruns"],
                      "late_frames": r["frames_plant_to_tcu"]["late"] + r["frames_tcu_to_plant"]["late"]}
    if "experiment_hub_ab" in res:
        e = res["experiment_hub_ab"]
        s["experiment_hub_ab"] = {
            **{f"lockstep_rt_{k[9:]}": v["median"] for k, v in e.items() if k.startswith("lockstep_")},
            **{f"hub_cpu_ms_per_cycle_{k[9:]}": v["cpu_ms_per_cycle"].get("hub")
               for k, v in e.items() if k.startswith("lockstep_")},
            "round_trip_ms_with_client": e["round_trip_with_client"]["p50_ms"],
            "trace_identical": e["trace_identical"]}
    if "experiment_campaign" in res:
        c = res["experiment_campaign"]
        s["experiment_campaign"] = {k: c.get(k) for k in (
            "points", "parallel_efficiency_2", "parallel_efficiency_2_cpu", "dask_overhead_per_point_s",
            "dask_overhead_cpu_per_point_s", "identical_results",
            "campaign_1000_wall_min_serial", "campaign_1000_wall_min_pool", "campaign_1000_wall_min_dask",
            "pool_start_s", "dask_start_s")}
        for name in ("serial", "pool", "dask"):
            s["experiment_campaign"][f"points_per_hour_{name}"] = (c.get(name) or {}).get("points_per_hour")
            s["experiment_campaign"][f"cpu_per_point_s_{name}"] = (c.get(name) or {}).get("cpu_per_point_s")
    if "rss_hub" in res:
        for n in ("plant", "tcu"):
            if n in res["rss_hub"]:
                s[f"rss_hub_{n}"] = res["rss_hub"][n]
    if "rss" in res:
        s["rss_mb_start"] = res["rss"]["rss_mb_start"]
        s["rss_mb_end"] = res["rss"]["rss_mb_end"]
        s["rss_growth_pct"] = res["rss"]["growth_pct"]
        s["rss_sim_s"] = res["rss"]["sim_time_s"]
    return s


def goal_checks(s: dict[str, Any]) -> list[tuple[str, str, str, bool | None]]:
    """(name, measured, goal, met) for the table."""
    rows = []

    def add(name, value, goal, met):
        rows.append((name, value, goal, met))
    f = lambda v, nd=1: "-" if v is None else f"{v:.{nd}f}"
    if "plant_only_rt" in s:
        add("plant_only_rt", f(s["plant_only_rt"]) + "x", ">= 100x", s["plant_only_rt"] >= 100)
    if "lockstep_inproc_rt" in s:
        add("lockstep_inproc_rt (python-can virtual)", f(s["lockstep_inproc_rt"]) + "x", ">= 30x",
            s["lockstep_inproc_rt"] >= 30)
        add("lockstep_inproc_rt (canbus.bus.LocalBus)", f(s["lockstep_inproc_local_rt"]) + "x", ">= 30x",
            s["lockstep_inproc_local_rt"] >= 30)
    if "lockstep_hub_rt" in s:
        add("lockstep_hub_rt (hub writes the trace)", f(s["lockstep_hub_rt"]) + "x", ">= 10x",
            s["lockstep_hub_rt"] >= 10)
        add("lockstep_hub_rt, two processes, no recorder", f(s["lockstep_hub_norec_rt"]) + "x", "(info)", None)
    if "round_trip_ms" in s:
        for k, v in s["round_trip_ms"].items():
            add(f"round trip/cycle {k}", f(v, 3) + " ms",
                f"limit {f(s['round_trip_limit_rt'][k])}x", None)
        if "lockstep_hub_fraction_of_limit" in s:
            add("lockstep_hub_rt / its round-trip limit", f(100 * s["lockstep_hub_fraction_of_limit"], 0) + " %",
                "(info)", None)
    if "realtime_jitter_ms" in s:
        j = s["realtime_jitter_ms"]
        add(f"realtime period dev p50/p99/max ({j['duration_s']:g} s)",
            f"{f(j['p50'], 3)}/{f(j['p99'], 3)}/{f(j['max'], 2)} ms", "p99 <= 1 ms",
            j["p99"] is not None and j["p99"] <= 1.0)
        add("realtime overruns / late frames", f"{j['overruns']} / {j['late_frames']}", "0 overruns",
            j["overruns"] == 0)
    if "timer_floor_ms" in s:
        t = s["timer_floor_ms"]
        add("timer floor: bare 10 ms loop, dev p99/max", f"{f(t['normal']['p99'], 3)}/{f(t['normal']['max'], 2)} ms"
            f" (FIFO {f(t['fifo']['p99'], 3)}/{f(t['fifo']['max'], 2)})", "(info)", None)
    for key, label in (("experiment_realtime_fifo_tcu", "TCU SCHED_FIFO"),
                       ("experiment_realtime_fifo_all", "all SCHED_FIFO")):
        if key in s:
            j = s[key]
            add(f"realtime, {label}: dev p50/p99/max, overruns", f"{f(j['p50'], 3)}/{f(j['p99'], 3)}/"
                f"{f(j['max'], 2)} ms, {j['overruns']}", "(experiment)", None)
    if "experiment_hub_ab" in s:
        e = s["experiment_hub_ab"]
        for key, label in (("can_remote_client", "python-can-remote server, recording client (before)"),
                           ("can_remote_none", "python-can-remote server, no trace"),
                           ("hubserver_deepcopy_tap", "threaded hubserver with deepcopy, tap"),
                           ("hubserver_threaded_tap", "threaded hubserver, tap (before the relay)"),
                           ("hubserver_client", "relay, recording client"),
                           ("hubserver_tap", "relay, tap (the runner now)"),
                           ("hubserver_none", "relay, no trace")):
            if f"lockstep_rt_{key}" in e:
                add(f"A/B lockstep hub: {label}", f"{f(e[f'lockstep_rt_{key}'])}x (hub "
                    f"{f(e[f'hub_cpu_ms_per_cycle_{key}'], 2)} ms/cycle)", "(experiment)", None)
        add("A/B round trip, relay, recording client", f(e["round_trip_ms_with_client"], 3) + " ms",
            "(experiment)", None)
        add("A/B traces decode to the before run", ", ".join(f"{k} {'yes' if v else 'NO'}"
                                                            for k, v in e["trace_identical"].items()),
            "(experiment)", None)
    if "experiment_campaign" in s:
        c = s["experiment_campaign"]
        add(f"campaign ({c['points']} x one_upshift): points/h serial / 2-process pool / 2 dask workers",
            f"{f(c['points_per_hour_serial'], 0)} / {f(c['points_per_hour_pool'], 0)} / "
            f"{f(c['points_per_hour_dask'], 0)}", "(experiment)", None)
        add("campaign: parallel efficiency, 2 processes (wall / CPU time)",
            f(100 * c["parallel_efficiency_2"], 0) + " % / " + f(100 * c["parallel_efficiency_2_cpu"], 0) + " %",
            ">= 85 %", c["parallel_efficiency_2"] >= 0.85)
        add("campaign: CPU per point serial / pool / dask",
            f"{f(c['cpu_per_point_s_serial'], 3)} / {f(c['cpu_per_point_s_pool'], 3)} / "
            f"{f(c['cpu_per_point_s_dask'], 3)} s", "(experiment)", None)
        add("campaign: dask overhead per point, wall / CPU; results identical",
            f"{f(c['dask_overhead_per_point_s'], 3)} / {f(c['dask_overhead_cpu_per_point_s'], 3)} s; "
            f"{'yes' if c['identical_results'] else 'NO'}", "(experiment)", None)
        add("campaign: 1,000 points wall serial / pool / dask",
            f"{f(c['campaign_1000_wall_min_serial'])} / {f(c['campaign_1000_wall_min_pool'])} / "
            f"{f(c['campaign_1000_wall_min_dask'])} min", "(experiment)", None)
    if "busload_pct" in s:
        b = s["busload_pct"]
        ok = b["measured"] is not None and abs(b["measured"] - b["computed"]) <= 2.0 and b["measured"] <= 35
        add("busload measured / computed", f"{f(b['measured'], 2)} / {f(b['computed'], 2)} %",
            "within 2 pts, <= 35 %", ok)
        add("busload, exact stuffing of the frames seen", f(b["measured_exact_stuffing"], 2) + " %", "(info)", None)
    if "rss_mb_start" in s:
        add(f"RSS start -> end ({s['rss_sim_s']:g} s lockstep)",
            f"{f(s['rss_mb_start'])} -> {f(s['rss_mb_end'])} MB ({s['rss_growth_pct']:+.1f} %)",
            "growth < 5 %", s["rss_growth_pct"] < 5.0)
    for n in ("plant", "tcu"):
        if f"rss_hub_{n}" in s:
            r = s[f"rss_hub_{n}"]
            add(f"RSS over the hub, {n} process", f"{f(r['rss_mb_start'])} -> {f(r['rss_mb_end'])} MB "
                f"({r['growth_pct']:+.1f} %)", "growth < 5 %", r["growth_pct"] < 5.0)
    return rows


def format_table(res: dict[str, Any]) -> str:
    rows = goal_checks(res["summary"])
    w0 = max(len(r[0]) for r in rows) if rows else 10
    w1 = max(len(r[1]) for r in rows) if rows else 10
    lines = [f"{'measure':<{w0}}  {'value':<{w1}}  {'goal':<22} met"]
    for name, value, goal, met in rows:
        lines.append(f"{name:<{w0}}  {value:<{w1}}  {goal:<22} {'-' if met is None else ('yes' if met else 'NO')}")
    m = res["machine"]
    lines.append(f"machine: {m.get('nproc')} CPUs ({m.get('cpu', '?')}), Python {m.get('python')}, "
                 f"load average {m.get('load_avg_start')} -> {m.get('load_avg_end')}, "
                 f"{_cpu_text(m.get('cpu_during_bench'))}; "
                 f"bench took {res['bench_wall_s']:.0f} s")
    return "\n".join(lines)


HUB_AB = (("can_remote", "client"), ("can_remote", None), ("hubserver-deepcopy", "tap"),
          ("hubserver-threaded", "tap"), ("hubserver", "client"), ("hubserver", "tap"), ("hubserver", None))
"""The hub A/B (``--experiments``): (server, recorder) of ``_hub_lockstep_once``; the
first is the runner's setup before the tap, the fourth before the relay, the sixth its
setup now."""


def bench_hub_ab(b: Budget, out: Path) -> dict[str, Any]:
    """EXPERIMENT: the lockstep over python-can-remote's own server (deep copy per
    receiver), canbus.hubserver's threaded server (with and without that copy) and its
    relay, the trace by a recording client, by the hub's tap, or none; interleaved run
    by run. Whether the traces decode to the same run; the round trip with a recording
    client on the relay."""
    from hil.trace import decode_trace
    res: dict[str, Any] = {"what": "hub server x recorder, interleaved"}
    runs: dict[str, list[dict]] = {}
    for i in range(b.hub_repeat):
        for server, rec in HUB_AB:
            key = f"{server.replace('-', '_')}_{rec or 'none'}"
            runs.setdefault(key, []).append(_hub_lockstep_once(b.hub_scenario, out / f"hubab_{key}_{i}", rec, server))
    for key, rs in runs.items():
        res[f"lockstep_{key}"] = {**_median_block([r["rt"] for r in rs]),
                                  "cpu_ms_per_cycle": rs[len(rs) // 2]["cpu_ms_per_cycle"],
                                  "frames_recorded": rs[0].get("frames_recorded")}
    ref = decode_trace(out / "hubab_can_remote_client_0" / "trace.log", keep_sequence=True).sequence
    res["trace_identical"] = {
        key: decode_trace(out / f"hubab_{key}_0" / "trace.log", keep_sequence=True).sequence == ref
        for key in ("hubserver_deepcopy_tap", "hubserver_threaded_tap", "hubserver_client", "hubserver_tap")}
    rr = [rtt_hub(b.rtt_cycles, True, out / f"ab_rtt_client_{i}", client=True) for i in range(b.rtt_repeat)]
    res["round_trip_with_client"] = sorted(rr, key=lambda r: r["p50_ms"])[len(rr) // 2]
    return res


def _cpu_text(c: dict | None) -> str:
    return "?" if not c else f"CPU busy {c['busy_pct']:.0f} %, steal {c['steal_pct']:.1f} %"


def format_markdown(res: dict[str, Any]) -> str:
    """The table as Markdown (bench.md beside bench.json)."""
    rows = goal_checks(res["summary"])
    lines = ["| measure | value | goal | met |", "|---|---|---|---|"]
    for name, value, goal, met in rows:
        lines.append(f"| {name} | {value} | {goal} | {'' if met is None else ('yes' if met else '**no**')} |")
    m = res["machine"]
    lines.append("")
    lines.append(f"Machine: {m.get('nproc')} vCPUs ({m.get('cpu', '?')}), {m.get('platform')}, Python "
                 f"{m.get('python')}, python-can {m.get('python_can')}, python-can-remote "
                 f"{m.get('python_can_remote')}; load average (1/5/15 min) {m.get('load_avg_start')} at the "
                 f"start, {m.get('load_avg_end')} at the end; over the whole bench "
                 f"{_cpu_text(m.get('cpu_during_bench'))} of both vCPUs (busy includes the bench "
                 f"itself; steal is time the host gave to other guests); the bench took "
                 f"{res['bench_wall_s']:.0f} s.")
    return "\n".join(lines) + "\n"


def _child_echo(channel: str) -> int:
    """Round-trip probe, the TCU's side: three frames per HIL_Sync, in one write as the
    TCU's lockstep loop sends them (canbus.bus.send_all)."""
    from canbus.bus import open_bus, send_all
    _, tcu_frames = _probe_frames()
    bus = open_bus("remote", channel)
    print("ready", flush=True)
    try:
        while True:
            m = bus.recv(30.0)
            if m is None:
                return 2
            if m.arbitration_id == 0x010:
                if m.data[7] == STOP_BYTE:
                    return 0
                send_all(bus, tcu_frames)
    finally:
        bus.shutdown()


def _child_sink(channel: str) -> int:
    """Round-trip probe, a recorder: receives everything until the probe's STOP."""
    from canbus.bus import open_bus
    bus = open_bus("remote", channel)
    print("ready", flush=True)
    n = 0
    try:
        while True:
            m = bus.recv(30.0)
            if m is None:
                return 2
            n += 1
            if m.arbitration_id == 0x010 and m.data[7] == STOP_BYTE:
                return 0
    finally:
        bus.shutdown()


def main(argv: list[str] | None = None) -> int:
    ap = cli.ArgumentParser(prog="python -m tools.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs, fewer repeats (~2 min)")
    ap.add_argument("--tiny", action="store_true", help=argparse.SUPPRESS)   # tests: seconds
    ap.add_argument("--out", default="hil-out/bench", type=cli.out_dir, help="directory for bench.json (default hil-out/bench)")
    ap.add_argument("--only", default=None, help="comma-separated: plant_only, lockstep_inproc, "
                    "lockstep_hub, round_trip, realtime, rss, rss_hub, runner_check, experiment_campaign")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--channel", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--scenario", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--timing-out", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--experiments", action="store_true",
                    help="also the experiments: the hub A/B (python-can-remote's server "
                    "against canbus.hubserver, threaded and relay, recording client / tap / "
                    "none); the real-time "
                    "run with the TCU at SCHED_FIFO priority")
    ap.add_argument("--shifts", type=int, default=None, metavar="N",
                    help="the shift experiment instead (tools.bench_shifts): N real-time runs of "
                    "full_acceleration against lockstep over the loop phases")
    ap.add_argument("--fifo", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--seconds", type=cli.positive_float, default=10.0, help=argparse.SUPPRESS)
    ap.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.rest and args.rest[0] == "--":
        args.rest = args.rest[1:]
    if args.child == "echo":
        return _child_echo(args.channel)
    if args.child == "sink":
        return _child_sink(args.channel)
    if args.child == "timer":
        return _child_timer(args.seconds, args.timing_out, args.fifo)
    if args.child == "rt-tcu":
        return _child_rt_tcu(args.channel, args.timing_out, args.fifo)
    if args.child == "rt-plant":
        return _child_rt_plant(args.channel, args.scenario, args.timing_out, args.fifo)
    if args.shifts is not None:
        from tools import bench_shifts
        return bench_shifts.main(["--realtime", str(args.shifts), "--out", str(args.out)])
    budget = TINY if args.tiny else QUICK if args.quick else FULL
    only = set(args.only.split(",")) if args.only else None
    res = run_bench(budget, Path(args.out), only, experiments=args.experiments)
    print(format_table(res))
    print(f"written: {Path(args.out) / 'bench.json'}, {Path(args.out) / 'bench.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
