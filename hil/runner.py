"""The HIL runner: a bus, the TCU and the plant as child processes, the trace, the report.

    transport: vcan0 where it exists, else the loopback hub on 127.0.0.1 (a child
               process of the runner), or ``virtual`` = the same closed loop in this
               process (hil.inproc)
    children:  ``python -m tcu`` first (it says "tcu: ready" once its bus is open), then
               ``python -m plant``, both with this interpreter (sys.executable); their
               output goes to DIR/tcu.log and DIR/plant.log
    recording: the runner is a third client on the bus and writes every frame to
               DIR/trace.log (candump -L), flushed as it goes
    supervision: a child that dies stops the other; the runner says which one died and
               how (exit code or signal), keeps the trace and the truth files written so
               far, writes what report it can and exits non-zero. Ctrl-C stops all
               cleanly (the children get the SIGINT of the terminal too and flush).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from plant import scenario as scn
from canbus import bus as canbus_bus
from canbus.hub import Hub
from hil.trace import TraceWriter

EXIT_OK, EXIT_CONFIG, EXIT_CHILD, EXIT_TRANSPORT, EXIT_TARGETS, EXIT_INT = 0, 1, 2, 3, 4, 130
READY_TIMEOUT_S = 60.0
STOP_GRACE_S = 5.0
END_GRACE_S = 15.0            # after the plant ends: time for the TCU to see STOP and exit
DRAIN_S = 0.3                 # recorder: keep listening this long after the children end
DEFAULT_OUT = "hil-out"


class RunError(RuntimeError):
    def __init__(self, message: str, code: int):
        super().__init__(message)
        self.code = code


@dataclass
class RunOptions:
    scenario: str | None = None
    vehicle: str | None = None
    calibration: str | None = None
    strategy: str | None = None           # override of the scenario's strategy
    transport: str = "auto"
    realtime: bool = False
    out: str | None = None
    port: int = 0
    quiet: bool = False
    echo_timeout_s: float | None = None
    dbc: str | None = None                # a DBC file instead of dbc/aclamt.dbc (both children)
    extra_env: dict[str, str] = field(default_factory=dict)


@dataclass
class RunResult:
    code: int
    out_dir: Path
    report: dict[str, Any] | None
    message: str = ""


# ---------------------------------------------------------------------- recording
class Recorder(threading.Thread):
    """Third client on the bus: every frame to trace.log, plus what the progress line shows."""

    def __init__(self, bus, writer: TraceWriter):
        super().__init__(name="hil-recorder", daemon=True)
        self.bus, self.writer = bus, writer
        self.stop_event = threading.Event()
        self.error: BaseException | None = None
        self.frames = 0
        self.k = -1
        self.gear = None
        self.phase = None
        self.speed_kph = None
        self.stop_seen = False
        self.last_rx = time.monotonic()
        self.kill_plan: tuple | None = None   # (Fault, {"tcu": Child, "plant": Child})
        self.killed: dict[str, Any] | None = None

    def run(self) -> None:
        try:
            while not self.stop_event.is_set():
                msg = self.bus.recv(0.1)
                if msg is None:
                    continue
                self.last_rx = time.monotonic()
                self.writer.write(msg)
                self.frames += 1
                self._peek(msg)
        except BaseException as e:  # the bus went away: keep what was written
            self.error = e
        finally:
            self.writer.flush()

    def _peek(self, msg) -> None:
        d = msg.data
        fid = msg.arbitration_id
        if fid == 0x010 and len(d) >= 6:
            if (d[1] >> 6) & 0x3 == 2:
                self.stop_seen = True
            else:
                self.k = int.from_bytes(d[2:6], "little")
        elif fid == 0x200 and len(d) >= 4:
            self.gear = d[2] & 0x0F
            self.phase = d[3]
        elif fid == 0x120 and len(d) >= 4:
            self.speed_kph = int.from_bytes(d[2:4], "little") * 0.01
        if self.kill_plan is not None and self.killed is None:
            self._maybe_kill()

    def _maybe_kill(self) -> None:
        """A scenario's kind = "kill" fault: SIGKILL the node the moment the trace shows
        the condition (from this thread: a frame later at most, not a polling period)."""
        f, children = self.kill_plan
        if self.k * 0.01 < f.t_start_s - 1e-9:
            return
        names = scn.SHIFT_PHASE_NAMES
        phase = names[self.phase] if self.phase is not None and self.phase < len(names) else None
        if f.at_phase is not None and phase != f.at_phase:
            return
        child = children[f.node]
        try:
            os.kill(child.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            return
        self.killed = {"node": f.node, "pid": child.proc.pid, "k": self.k,
                       "t_s": round(self.k * 0.01, 3), "wall": time.time(), "phase": phase}

    def stop(self, drain_s: float = DRAIN_S) -> None:
        time.sleep(drain_s)
        self.stop_event.set()
        self.join(2.0)
        self.writer.close()


# ----------------------------------------------------------------------- children
class Child:
    """One child process; its output lines go to a log file and are watched."""

    def __init__(self, name: str, argv: list[str], env: dict[str, str], log_path: Path,
                 ready_marker: str | None = None):
        self.name = name
        self.argv = argv
        self.log_path = log_path
        self.ready = threading.Event()
        self.last_line = ""
        self.lines: list[str] = []
        self._ready_marker = ready_marker
        self.proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, text=True, bufsize=1)
        self._log = open(log_path, "w", buffering=1)
        self._thread = threading.Thread(target=self._pump, name=f"hil-{name}-out", daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        for line in self.proc.stdout:
            self._log.write(line)
            line = line.rstrip("\n")
            if line.strip():
                self.last_line = line
                self.lines.append(line)
                del self.lines[:-50]
            if self._ready_marker and line.startswith(self._ready_marker):
                self.ready.set()
        self._log.flush()

    def poll(self) -> int | None:
        return self.proc.poll()

    def stop(self, grace_s: float = STOP_GRACE_S) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.close()

    def wait(self, timeout: float) -> int | None:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def close(self) -> None:
        self._thread.join(2.0)
        if not self._log.closed:
            self._log.close()

    def how(self) -> str:
        rc = self.proc.returncode
        if rc is None:
            return "still running"
        if rc < 0:
            try:
                return f"killed by signal {signal.Signals(-rc).name}"
            except ValueError:
                return f"killed by signal {-rc}"
        return f"exit code {rc}"


def _child_env(cfg: canbus_bus.BusConfig, extra: dict[str, str]) -> dict[str, str]:
    env = dict(os.environ)
    env.update(cfg.env())
    env.update(extra)
    env["PYTHONUNBUFFERED"] = "1"
    # the children import this checkout, wherever they are started from
    root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


# ------------------------------------------------------------------------ progress
class Progress:
    def __init__(self, quiet: bool, total_s: float, stream=sys.stdout):
        self.quiet = quiet
        self.total_s = total_s
        self.stream = stream
        self.tty = hasattr(stream, "isatty") and stream.isatty()
        self.last = 0.0
        self.t0 = time.monotonic()
        self.shown = False

    def update(self, t_sim: float, gear, phase, speed, frames: int, force: bool = False) -> None:
        if self.quiet:
            return
        now = time.monotonic()
        period = 0.2 if self.tty else 5.0
        if not force and now - self.last < period:
            return
        self.last = now
        from hil.report import PHASE_NAMES
        ph = PHASE_NAMES.get(phase, "-") if phase is not None else "-"
        pct = 100.0 * t_sim / self.total_s if self.total_s else 0.0
        line = (f"t={t_sim:6.2f}/{self.total_s:.1f} s ({pct:3.0f}%)  gear {gear if gear is not None else '-'}"
                f"  {ph:<15} v={speed if speed is not None else 0:6.1f} km/h  frames {frames}"
                f"  wall {now - self.t0:5.1f} s")
        if self.tty:
            self.stream.write("\r" + line + "\033[K")
        else:
            self.stream.write(line + "\n")
        self.stream.flush()
        self.shown = True

    def done(self) -> None:
        if self.shown and self.tty and not self.quiet:
            self.stream.write("\n")
            self.stream.flush()


def say(text: str) -> None:
    print(f"hil: {text}", flush=True)


# ---------------------------------------------------------------------- validation
def validate_inputs(opts: RunOptions) -> scn.Scenario:
    """Load the scenario and check the vehicle and calibration files before any process
    starts; a bad one raises RunError naming the key and the reason."""
    try:
        sc = scn.load(opts.scenario)
    except scn.ScenarioError as e:
        raise RunError(f"refused: {e}", EXIT_CONFIG) from None
    from plant.model import FAULTS as plant_faults
    for i, f in enumerate(sc.faults):
        if f.kind == "plant" and f.name not in plant_faults:
            raise RunError(f"refused: scenario {sc.source}: key 'faults[{i}].name': {f.name!r} is not a "
                           f"plant fault (known: {', '.join(sorted(plant_faults))})", EXIT_CONFIG)
        if f.kind == "plant" and f.params:
            raise RunError(f"refused: scenario {sc.source}: key 'faults[{i}].params': the plant model's "
                           f"faults take no parameters", EXIT_CONFIG)
    if opts.vehicle is not None:
        from plant import params
        try:
            params.load_vehicle(opts.vehicle)
        except Exception as e:
            raise RunError(f"refused vehicle {opts.vehicle}: {e}", EXIT_CONFIG) from None
    if opts.calibration is not None:
        from tcu import calibration
        try:
            calibration.load_calibration(opts.calibration)
        except Exception as e:
            raise RunError(f"refused calibration {opts.calibration}: {e}", EXIT_CONFIG) from None
    if opts.dbc is not None:
        from dbc.codec import Codec
        try:
            Codec(opts.dbc)
        except Exception as e:
            raise RunError(f"refused DBC: {e}", EXIT_CONFIG) from None   # e names the file
    return sc


def default_out(sc: scn.Scenario) -> Path:
    return Path(DEFAULT_OUT) / sc.name


# ---------------------------------------------------------------------------- run
def run(opts: RunOptions) -> RunResult:
    try:
        sc = validate_inputs(opts)
    except RunError as e:
        say(str(e))
        return RunResult(e.code, Path(opts.out or "."), None, str(e))
    out = Path(opts.out) if opts.out else default_out(sc)
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("trace.log", "plant.csv", "events.json", "report.json", "report.md", "plot.png"):
        try:
            (out / stale).unlink()
        except FileNotFoundError:
            pass
    strategy = opts.strategy or sc.strategy
    try:
        kind, cfg = canbus_bus.choose_transport(opts.transport)
    except canbus_bus.BusOpenError as e:
        say(str(e))
        return RunResult(EXIT_TRANSPORT, out, None, str(e))
    mode = "realtime" if opts.realtime else "lockstep"
    if kind == "virtual" and sc.kills:
        say("refused: a kind = \"kill\" fault needs two processes: use --transport hub or socketcan")
        return RunResult(EXIT_CONFIG, out, None, "kill on virtual")
    if kind == "virtual":
        if opts.realtime:
            say("--realtime needs two processes: use --transport hub or socketcan")
            return RunResult(EXIT_CONFIG, out, None, "realtime on virtual")
        return _run_inproc(sc, opts, out, strategy)
    say(f"scenario {sc.name} ({sc.duration_s:g} s), strategy {strategy or 'calibration'}, "
        f"{mode}, transport {kind}, out {out}")
    hub = None
    recorder = None
    children: list[Child] = []
    code, message = EXIT_OK, ""
    t_wall0 = time.monotonic()
    interrupted = False
    try:
        if kind == "hub":
            hub = Hub(opts.port, log_path=out / "hub.log")
            hub.start()
            cfg = hub.bus_config
            say(f"hub on {hub.url}")
        bus = canbus_bus.open_bus(cfg.interface, cfg.channel)
        recorder = Recorder(bus, TraceWriter(out / "trace.log",
                                             channel=cfg.channel if kind == "socketcan" else "hub0"))
        recorder.start()
        env = _child_env(cfg, opts.extra_env)
        tcu_argv = [sys.executable, "-m", "tcu", *cfg.argv()]
        if opts.calibration:
            tcu_argv += ["--calibration", str(opts.calibration)]
        if strategy:
            tcu_argv += ["--strategy", strategy]
        if opts.realtime:
            tcu_argv.append("--realtime")
        if opts.dbc:
            tcu_argv += ["--dbc", str(opts.dbc)]
        plant_argv = [sys.executable, "-m", "plant", *cfg.argv(), "--scenario",
                      str(scn.resolve(opts.scenario)), "--out", str(out), "--quiet"]
        if opts.vehicle:
            plant_argv += ["--vehicle", str(opts.vehicle)]
        if opts.realtime:
            plant_argv.append("--realtime")
        if opts.echo_timeout_s is not None:
            plant_argv += ["--echo-timeout", str(opts.echo_timeout_s)]
        if opts.dbc:
            plant_argv += ["--dbc", str(opts.dbc)]
        from tcu.__main__ import READY_LINE
        tcu = Child("tcu", tcu_argv, env, out / "tcu.log", ready_marker=READY_LINE)
        children.append(tcu)
        t_ready = time.monotonic()
        while not tcu.ready.wait(0.1):
            if tcu.poll() is not None:
                tcu.close()
                raise RunError(f"tcu died at start ({tcu.how()}): {tcu.last_line}", EXIT_CHILD)
            if time.monotonic() - t_ready > READY_TIMEOUT_S:
                raise RunError(f"tcu not ready within {READY_TIMEOUT_S:.0f} s", EXIT_CHILD)
        plant = Child("plant", plant_argv, env, out / "plant.log")
        children.append(plant)
        if sc.kills:
            recorder.kill_plan = (sc.kills[0], {"tcu": tcu, "plant": plant})
        code, message = _supervise(plant, tcu, recorder, hub, sc, opts)
    except RunError as e:
        code, message = e.code, str(e)
    except canbus_bus.BusOpenError as e:
        code, message = EXIT_TRANSPORT, str(e)
    except KeyboardInterrupt:
        interrupted = True
        code, message = EXIT_INT, "interrupted (Ctrl-C): children stopped, logs flushed"
    finally:
        for c in children:
            if c.poll() is None:
                # on Ctrl-C the children got the SIGINT too: give them time to flush
                rc = c.wait(STOP_GRACE_S if interrupted else 0.0)
                if rc is None:
                    c.stop()
            c.close()
        if recorder is not None:
            recorder.stop(DRAIN_S if not interrupted else 0.0)
            try:
                recorder.bus.shutdown()
            except Exception:
                pass
        if hub is not None:
            hub.stop()
    wall = time.monotonic() - t_wall0
    if message:
        say(message)
    report = _finish(out, sc, kind, mode, strategy, wall, code, children, opts,
                     killed=recorder.killed if recorder is not None else None)
    return RunResult(code, out, report, message)


def _let_end(*children: Child, grace_s: float = 3.0) -> None:
    """The bus is gone: the children notice it themselves and write their files; stop
    those that do not within grace_s."""
    t0 = time.monotonic()
    for c in children:
        c.wait(max(0.0, grace_s - (time.monotonic() - t0)))
    for c in children:
        c.stop()


def _supervise(plant: Child, tcu: Child, recorder: Recorder, hub, sc: scn.Scenario,
               opts: RunOptions) -> tuple[int, str]:
    progress = Progress(opts.quiet, sc.duration_s)
    t_plant_end = t_tcu_end = None
    try:
        while True:
            progress.update(max(recorder.k, 0) * 0.01, recorder.gear, recorder.phase,
                            recorder.speed_kph, recorder.frames)
            if recorder.killed is not None:
                return _after_kill(plant, tcu, recorder, progress)
            rp, rt = plant.poll(), tcu.poll()
            if hub is not None and ((rp or 0) != 0 or (rt or 0) != 0):
                time.sleep(0.3)      # a child that lost the bus may notice before we do
            if hub is not None and not hub.alive():
                _let_end(plant, tcu)
                return EXIT_TRANSPORT, (f"the hub died; plant and tcu stopped (plant {plant.how()}, "
                                        f"tcu {tcu.how()})")
            if rp is not None and rp != 0:
                tcu.stop()
                return EXIT_CHILD, f"plant died ({plant.how()}): {plant.last_line}; stopped the tcu"
            if rt is not None and rt != 0:
                plant.stop()
                return EXIT_CHILD, f"tcu died ({tcu.how()}): {tcu.last_line}; stopped the plant"
            if rp == 0 and rt == 0:
                progress.update(max(recorder.k, 0) * 0.01, recorder.gear, recorder.phase,
                                recorder.speed_kph, recorder.frames, force=True)
                return EXIT_OK, ""
            if rp == 0:
                t_plant_end = t_plant_end or time.monotonic()
                if time.monotonic() - t_plant_end > END_GRACE_S:
                    tcu.stop()
                    return EXIT_CHILD, (f"tcu did not exit {END_GRACE_S:.0f} s after the plant's STOP "
                                        f"({tcu.how()}); stopped it")
            if rt == 0 and rp is None:
                # the TCU ends on the plant's STOP; the plant may still be writing its files
                t_tcu_end = t_tcu_end or time.monotonic()
                if time.monotonic() - t_tcu_end > END_GRACE_S:
                    plant.stop()
                    why = "after the plant's STOP" if recorder.stop_seen else "before the plant's STOP"
                    return EXIT_CHILD, f"tcu exited {why} but the plant did not end; stopped the plant"
            if recorder.error is not None:
                _let_end(plant, tcu)
                return EXIT_TRANSPORT, f"recording failed: {recorder.error}; plant and tcu stopped"
            time.sleep(0.05)
    finally:
        progress.done()


# what the survivor of a kill must do by itself: detect the silence, run into its safe
# state, end with its "peer lost" exit code (plant and tcu: 2), within this wall time
SURVIVOR_EXIT = {"plant": 2, "tcu": 2}
SURVIVOR_TIMEOUT_S = 120.0


def _after_kill(plant: Child, tcu: Child, recorder: Recorder, progress: Progress) -> tuple[int, str]:
    k = recorder.killed
    victim, survivor = (tcu, plant) if k["node"] == "tcu" else (plant, tcu)
    victim.wait(5.0)
    say(f"killed the {victim.name} (SIGKILL) at t={k['t_s']:.2f} s, phase {k['phase']}; "
        f"the {survivor.name} must notice by itself")
    t0 = time.monotonic()
    while survivor.poll() is None:
        progress.update(max(recorder.k, 0) * 0.01, recorder.gear, recorder.phase,
                        recorder.speed_kph, recorder.frames)
        if time.monotonic() - t0 > SURVIVOR_TIMEOUT_S:
            survivor.stop()
            return EXIT_CHILD, (f"the {survivor.name} did not end {SURVIVOR_TIMEOUT_S:.0f} s after the "
                                f"{victim.name} was killed; stopped it")
        time.sleep(0.05)
    rc = survivor.proc.returncode
    if rc != SURVIVOR_EXIT[survivor.name]:
        return EXIT_CHILD, (f"the {survivor.name} ended with {survivor.how()} after the {victim.name} was "
                            f"killed (expected exit code {SURVIVOR_EXIT[survivor.name]}: peer lost): "
                            f"{survivor.last_line}")
    return EXIT_OK, ""


def _plant_loop_wall(children: list[Child]) -> float | None:
    """Wall time of the plant's loop alone (its 'done:' line), without process start-up."""
    import re
    for c in children:
        if c.name == "plant":
            for line in c.lines:
                m = re.search(r"done: [\d.]+ s simulated in ([\d.]+) s wall", line)
                if m:
                    return float(m.group(1))
    return None


def _realtime_stats(children: list[Child]) -> dict[str, dict[str, float]]:
    """Overruns and the latest cycle of each child in real time (their last lines)."""
    import re
    out = {}
    for c in children:
        for line in c.lines:
            m = re.search(r"(\d+) overruns, max late ([\d.]+) ms", line)
            if m:
                out[c.name] = {"overruns": int(m.group(1)), "max_late_ms": float(m.group(2))}
    return out


def _finish(out: Path, sc: scn.Scenario, kind: str, mode: str, strategy: str | None, wall: float,
            code: int, children: list[Child], opts: RunOptions,
            killed: dict | None = None) -> dict | None:
    from hil import plot, report
    meta = {"scenario": sc.name, "scenario_def": sc.to_dict(), "transport": kind, "mode": mode,
            "killed": killed, "child_last_lines": {c.name: c.last_line for c in children},
            "calibration": opts.calibration,
            "wall_time_s": wall, "strategy": strategy, "loop_wall_time_s": _plant_loop_wall(children),
            "exit_codes": {c.name: c.proc.returncode for c in children},
            "realtime": _realtime_stats(children) if mode == "realtime" else None,
            "result": "ok" if code == EXIT_OK else f"failed (code {code})"}
    if not (out / "trace.log").is_file():
        return None
    meta["kickdown_reference"] = _kickdown_reference(sc, opts, strategy)
    try:
        r = report.write_report(out, meta)
    except Exception as e:  # a report of a broken run must not hide the run's own message
        say(f"no report: {type(e).__name__}: {e}")
        return None
    try:
        plot.plot_run(out, title=f"{sc.name} ({strategy or 'acl'}, {kind}, {mode})")
    except Exception as e:
        say(f"no plot: {type(e).__name__}: {e}")
    if not opts.quiet:
        for line in report.summary_lines(r):
            print(line)
        print(f"files: {out}/report.md, report.json, plot.png, trace.log")
    return r


def _kickdown_reference(sc: scn.Scenario, opts: RunOptions, strategy: str | None) -> dict | None:
    """The same run with kick-down off (hil/kickdown.py), for a scenario with a kick-down."""
    from hil import kickdown
    if kickdown.pedal_time(sc) is None:
        return None
    vehicle = None
    try:
        if opts.vehicle:
            from plant import params
            vehicle = params.load_vehicle(opts.vehicle)
        return kickdown.reference(sc, vehicle=vehicle, calibration=opts.calibration,
                                  strategy=strategy, dbc=opts.dbc)
    except Exception as e:   # the reference is a measurement: its failure must not hide the run
        say(f"no kick-down reference: {type(e).__name__}: {e}")
        return None


def _run_inproc(sc: scn.Scenario, opts: RunOptions, out: Path, strategy: str | None) -> RunResult:
    from hil import inproc, plot, report
    from plant.restbus import LockstepTimeout
    say(f"scenario {sc.name} ({sc.duration_s:g} s), strategy {strategy or 'calibration'}, "
        f"lockstep, transport virtual (one process), out {out}")
    vehicle = cal = None
    if opts.vehicle:
        from plant import params
        vehicle = params.load_vehicle(opts.vehicle)
    if opts.calibration:
        from tcu import calibration
        cal = calibration.load_calibration(opts.calibration)
    progress = Progress(opts.quiet, sc.duration_s)
    code, message = EXIT_OK, ""
    t0 = time.monotonic()
    try:
        res = inproc.run(sc, vehicle=vehicle, calibration=cal, strategy=strategy, out=out, dbc=opts.dbc,
                         progress=lambda k, p: progress.update(p.t, None, None, p.model.v_veh * 3.6, 0))
        wall = res.wall_time_s
    except LockstepTimeout as e:
        code, message, wall = EXIT_CHILD, str(e), time.monotonic() - t0
    except KeyboardInterrupt:
        code, message, wall = EXIT_INT, "interrupted (Ctrl-C)", time.monotonic() - t0
    progress.done()
    if message:
        say(message)
    meta = {"scenario": sc.name, "scenario_def": sc.to_dict(), "transport": "virtual",
            "mode": "lockstep", "wall_time_s": wall, "strategy": strategy,
            "result": "ok" if code == EXIT_OK else f"failed (code {code})"}
    meta["kickdown_reference"] = _kickdown_reference(sc, opts, strategy)
    r = report.write_report(out, meta)
    plot.plot_run(out, title=f"{sc.name} ({strategy or 'acl'}, virtual, lockstep)")
    if not opts.quiet:
        for line in report.summary_lines(r):
            print(line)
        print(f"files: {out}/report.md, report.json, plot.png, trace.log")
    return RunResult(code, out, r, message)


# ------------------------------------------------------------------------ compare
COMPARE_SCENARIOS = (("acl", "full_acceleration"), ("amt", "full_acceleration_amt"),
                     ("mt", "full_acceleration_mt"))


def compare(out: str | Path | None = None, transport: str = "auto", quiet: bool = False,
            vehicle: str | None = None, calibration: str | None = None) -> int:
    from hil import plot
    out = Path(out or Path(DEFAULT_OUT) / "compare")
    out.mkdir(parents=True, exist_ok=True)
    runs, reports, worst = {}, {}, EXIT_OK
    for strat, name in COMPARE_SCENARIOS:
        res = run(RunOptions(scenario=name, strategy=strat, transport=transport, out=str(out / strat),
                             quiet=True, vehicle=vehicle, calibration=calibration))
        if not quiet:
            say(f"{strat}: {'done' if res.code == EXIT_OK else f'failed (code {res.code})'}, "
                f"files in {out / strat}")
        if res.code == EXIT_INT:
            return EXIT_INT
        worst = worst or res.code
        runs[strat] = out / strat
        reports[strat] = res.report
    summary = {}
    for strat, r in reports.items():
        if r is None:
            summary[strat] = None
            continue
        ups = [s for s in r["shifts"] if s["kind"] == "upshift"]
        summary[strat] = {
            "scenario": r["scenario"], "sim_time_s": r["sim_time_s"], "wall_time_s": r["wall_time_s"],
            "final_speed_kph": r.get("final_speed_kph"),
            "upshifts": [{k: s.get(k) for k in ("from_gear", "to_gear", "t_start_s", "duration_s",
                                                 "min_accel_gearless_mps2", "mean_accel_gearless_mps2",
                                                 "peak_jerk_mps3", "engage_slip_rpm", "clash",
                                                 "acl_energy_J", "clutch_energy_J")} for s in ups],
            "targets_pass": sum(c["pass"] for c in r["targets"]), "targets": len(r["targets"]),
        }
    (out / "compare.json").write_text(json.dumps(summary, indent=1) + "\n")
    plot.plot_compare(runs, out / "compare.png")
    if not quiet:
        print("gearless acceleration [m/s^2] and duration [s] per upshift:")
        print(f"{'strategy':8} {'shift':6} {'a_min':>6} {'a_mean':>6} {'dur':>5} {'jerk':>6}")
        f = lambda v, nd=2: "-" if v is None else f"{v:.{nd}f}"  # noqa: E731
        for strat, s in summary.items():
            for u in (s or {}).get("upshifts", []):
                print(f"{strat:8} {u['from_gear']}->{u['to_gear']:<3} {f(u['min_accel_gearless_mps2']):>6} "
                      f"{f(u['mean_accel_gearless_mps2']):>6} {f(u['duration_s']):>5} "
                      f"{f(u['peak_jerk_mps3'], 1):>6}")
        print(f"files: {out}/compare.png, compare.json")
    return worst
