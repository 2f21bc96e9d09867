"""The HIL runner: a bus, the TCU and the plant as child processes, the trace, the report.

    transport: vcan0 where it exists, else the loopback hub on 127.0.0.1 (a child
               process of the runner), or ``virtual`` = the same closed loop in this
               process (hil.inproc)
    children:  ``python -m tcu`` first (it says "tcu: ready" once its bus is open), then
               ``python -m plant``, both with this interpreter (sys.executable); their
               output goes to DIR/tcu.log and DIR/plant.log
    recording: every frame to DIR/trace.log (candump -L), flushed as it goes: on the hub
               by the hub process itself (its bus tap, canbus.hubserver: no third
               client), the runner following the file for its progress line; on
               SocketCAN by the runner as a third client (``Recorder``). A kind = "kill"
               fault adds a client on the hub that watches the frames for the moment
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
from hil.trace import TRACE_LINE as _TRACE_LINE, TraceWriter

EXIT_OK, EXIT_CONFIG, EXIT_CHILD, EXIT_TRANSPORT, EXIT_TARGETS, EXIT_INT = 0, 1, 2, 3, 4, 130
EXIT_USAGE = 2                # a wrong argument (the CLI's parser says it before the runner)
EXIT_REALTIME = 5             # --check: a real-time run broke its period (not the TCU's fault)
READY_TIMEOUT_S = 180.0       # generous: a loaded machine, or the micro-VM's emulated CPU
STOP_GRACE_S = 5.0
AFTER_RUN_MAX_S = 900.0       # tcu --after-run with a RunOptions.after_run hook: the runner ends it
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
    allow_mismatch: bool = False          # vehicle and calibration disagree: warn instead of refusing
    sets: tuple[str, ...] = ()            # --set KEY=VALUE tolerances (plant.tolerances)
    nvm: str | None = None                # the TCU's NVM file (fault memory), passed to tcu --nvm
    bus_timing: str | None = None         # lockstep's bus model, plant.bustiming keys (to move
                                          # into the --set tolerance registry)
    extra_env: dict[str, str] = field(default_factory=dict)
    plot: bool = True                     # plot.png (a campaign's points leave it out: it costs a run)
    log_format: str = "candump"           # "mf4": trace.mf4 (the bus) and decoded.mf4 (hil.mdf) too
    # a tester's end of the run: called once the plant has ended, with a callable that says
    # whether the TCU still runs; the TCU stays on the bus for it (tcu --after-run) until it
    # returns, then is terminated (tools.fault_table.run_with_tester reads the fault memory)
    after_run: Callable[[Callable[[], bool]], None] | None = None


@dataclass
class RunResult:
    code: int                     # the exit code of hil run (EXIT_*)
    out_dir: Path                 # where the results are (the old ones if it recorded nothing)
    report: Any                   # hil.results.Report (report.json, typed views), or None
    message: str = ""             # the one line of a failure

    @property
    def passed(self) -> bool:
        """The run ended well and every target and check passed (hil run --check)."""
        return self.code == EXIT_OK and self.report is not None and self.report.passed


# ---------------------------------------------------------------------- recording
class Recorder(threading.Thread):
    """Third client on the bus: every frame to trace.log (``writer``; None: only watch),
    plus what the progress line shows and the moment of a scenario's kill."""

    def __init__(self, bus, writer: TraceWriter | None):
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
                if self.writer is not None:
                    self.writer.write(msg)
                self.frames += 1
                self._peek(msg)
        except BaseException as e:  # the bus went away: keep what was written
            self.error = e
        finally:
            if self.writer is not None:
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
        if self.writer is not None:
            self.writer.close()


class _Frame:
    __slots__ = ("arbitration_id", "data")

    def __init__(self, arbitration_id: int, data: bytes):
        self.arbitration_id, self.data = arbitration_id, data


class TraceFollower(Recorder):
    """What the progress line shows, from the trace the hub writes (its bus tap): the
    file is read as it grows, no bus client. Kills need a :class:`Recorder` (a frame
    later at most); this one is up to a tap period plus a poll period behind."""

    POLL_S = 0.05

    def __init__(self, path: Path):
        super().__init__(None, None)
        self.path = Path(path)

    def run(self) -> None:
        pos, rest = 0, b""
        try:
            while not self.stop_event.wait(self.POLL_S):
                try:
                    with open(self.path, "rb") as f:
                        f.seek(pos)
                        chunk = f.read()
                except FileNotFoundError:
                    continue
                if not chunk:
                    continue
                pos += len(chunk)
                lines = (rest + chunk).split(b"\n")
                rest = lines.pop()
                for line in lines:
                    m = _TRACE_LINE.match(line.decode(errors="replace"))
                    if m:
                        self.last_rx = time.monotonic()
                        self.frames += 1
                        self._peek(_Frame(int(m.group(3), 16), bytes.fromhex(m.group(4))))
        except BaseException as e:  # noqa: BLE001 - reported by the supervisor
            self.error = e

    def stop(self, drain_s: float = 0.0) -> None:
        self.stop_event.set()
        self.join(2.0)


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
    def __init__(self, quiet: bool, total_s: float, stream=None):
        self.quiet = quiet
        self.total_s = total_s
        stream = stream if stream is not None else sys.stdout   # the one of now, not of import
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
    from plant.tolerances import ToleranceError
    try:
        sc = scn.with_settings(scn.load(opts.scenario), opts.sets)
    except (scn.ScenarioError, ToleranceError) as e:
        raise RunError(f"refused: {e}", EXIT_CONFIG) from None
    from plant.model import FAULTS as plant_faults
    for i, f in enumerate(sc.faults):
        if f.kind == "plant" and f.name not in plant_faults:
            from canbus.cli import did_you_mean
            raise RunError(f"refused: scenario {sc.source}: key 'faults[{i}].name': {f.name!r} is not a "
                           f"plant fault ({did_you_mean(f.name, sorted(plant_faults), 'known')})", EXIT_CONFIG)
        if f.kind == "plant" and f.params:
            raise RunError(f"refused: scenario {sc.source}: key 'faults[{i}].params': the plant model's "
                           f"faults take no parameters", EXIT_CONFIG)
    from plant import params
    from tcu import calibration
    try:
        vehicle = params.load_vehicle(opts.vehicle)
    except Exception as e:
        raise RunError(f"refused vehicle {opts.vehicle}: {e}", EXIT_CONFIG) from None
    try:
        cal = calibration.load_calibration(opts.calibration)
    except Exception as e:
        raise RunError(f"refused calibration {opts.calibration}: {e}", EXIT_CONFIG) from None
    _check_agreement(vehicle, cal, opts)
    if opts.bus_timing:
        from plant import bustiming
        try:
            timing = bustiming.parse(opts.bus_timing)
        except bustiming.BusTimingError as e:
            raise RunError(f"refused --bus-timing: {e}", EXIT_CONFIG) from None
        if opts.realtime and timing.active:
            raise RunError("refused --bus-timing: in real time the bus has its own timing "
                           "(lockstep only)", EXIT_CONFIG)
    if opts.dbc is not None:
        from dbc.codec import Codec
        try:
            Codec(opts.dbc)
        except Exception as e:
            raise RunError(f"refused DBC: {e}", EXIT_CONFIG) from None   # e names the file
    return sc


def _check_agreement(vehicle, cal, opts: RunOptions) -> None:
    """The coupled keys of the vehicle file and the calibration (hil.agreement): a
    disagreement refuses the run in one line, or is one warning with allow_mismatch."""
    from hil import agreement
    bad = agreement.check(vehicle, cal)
    if not bad:
        return
    from plant.params import DEFAULT_VEHICLE_PATH
    from tcu.calibration import DEFAULT_PATH
    line = agreement.mismatch_line(bad, str(opts.vehicle or DEFAULT_VEHICLE_PATH),
                                   str(opts.calibration or DEFAULT_PATH))
    if not opts.allow_mismatch:
        raise RunError(f"refused: {line}", EXIT_CONFIG)
    if not opts.quiet:
        say(f"warning (--allow-mismatch): {line}")


def default_out(scenario: str | Path | None) -> Path:
    """hil-out/ and the scenario file's name without .toml (a copy of kickdown.toml named
    my.toml writes into hil-out/my, whatever its ``name`` key says)."""
    return Path(DEFAULT_OUT) / scn.resolve(scenario).stem


# ------------------------------------------------------------------------- planning
@dataclass(frozen=True)
class Plan:
    """A run that passed every check (files, transport, kernel, mode, output directory):
    nothing has been written or deleted yet."""
    sc: scn.Scenario
    out: Path                       # where the results go (the old ones stay until then)
    kind: str                       # socketcan | hub | virtual
    cfg: canbus_bus.BusConfig | None
    mode: str                       # lockstep | realtime
    strategy: str | None            # --strategy, else the scenario's (None: the calibration's)
    provenance: Any = None          # hil.provenance.Provenance: every input with its hash


def plan_run(opts: RunOptions) -> Plan:
    """Every check of a run, in order, before anything is written: the files
    (validate_inputs), the output directory, the transport and the kernel's support of
    it, the mode against the transport, a hub port already in use. Raises RunError."""
    sc = validate_inputs(opts)
    out = Path(opts.out) if opts.out else default_out(opts.scenario)
    _check_out(out)
    try:
        kind, cfg = canbus_bus.choose_transport(opts.transport)
    except canbus_bus.BusOpenError as e:
        raise RunError(str(e), EXIT_TRANSPORT) from None
    if kind == "virtual" and sc.kills:
        raise RunError("refused: a kind = \"kill\" fault needs two processes: use --transport hub "
                       "or socketcan", EXIT_CONFIG)
    if kind == "virtual" and opts.realtime:
        raise RunError("--realtime needs two processes: use --transport hub or socketcan", EXIT_CONFIG)
    if kind == "hub" and opts.port:
        from canbus.hub import HOST, accepts
        if accepts(opts.port, HOST):
            raise RunError(f"port {opts.port} on {HOST} is already in use: pick another or let the "
                           f"hub choose (--port 0)", EXIT_TRANSPORT)
    from hil import provenance
    return Plan(sc=sc, out=out, kind=kind, cfg=cfg, mode="realtime" if opts.realtime else "lockstep",
                strategy=opts.strategy or sc.strategy,
                provenance=provenance.collect(scn.resolve(opts.scenario), opts.vehicle, opts.calibration,
                                              opts.dbc, set_values(opts), nvm=opts.nvm))


def set_values(opts: RunOptions) -> dict[str, Any]:
    """The run's --set keys as {key: value} (checked by validate_inputs before)."""
    from plant import tolerances
    return dict(tolerances.parse_sets(opts.sets)) if opts.sets else {}


def _check_out(out: Path) -> None:
    """The output directory can be made: neither it nor its nearest existing parent is a
    file (the same rule as ``canbus.cli.out_dir`` for --out)."""
    if out.exists() and not out.is_dir():
        raise RunError(f"refused: --out {out} exists and is not a directory", EXIT_USAGE)
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise RunError(f"refused: --out {out}: {parent} is a file, not a directory", EXIT_USAGE)
            break


# ------------------------------------------------------------------ the run's files
RUN_FILES = ("trace.log", "plant.csv", "events.json", "report.json", "report.md", "plot.png",
             "plant.log", "tcu.log", "hub.log", "trace.mf4", "decoded.mf4")
PARTIAL_PREFIX = ".partial-"


class Workdir:
    """A fresh directory OUT/.partial-XXXXXXXX that a run writes into; :meth:`publish`
    moves its files into OUT only once it has recorded at least one frame (trace.log not
    empty): then each file of the run replaces the old one of its name (``os.replace``,
    atomic per file) and the old run's files that this run did not make (hub.log of a
    hub run after a virtual one ...) are removed; other files in OUT are left alone. A
    run that recorded nothing (it failed before the first frame, or raised) leaves OUT
    as it was. The partial directory is removed in every case but a SIGKILL of the
    runner itself."""

    def __init__(self, out: Path):
        import tempfile
        self.out = out
        out.mkdir(parents=True, exist_ok=True)
        self.path = Path(tempfile.mkdtemp(prefix=PARTIAL_PREFIX, dir=out))

    def recorded(self) -> bool:
        trace = self.path / "trace.log"
        return trace.is_file() and trace.stat().st_size > 0

    def publish(self) -> bool:
        """Move the run's files into OUT if it recorded something; True if it did."""
        ok = self.recorded()
        if ok:
            made = {p.name for p in self.path.iterdir() if p.is_file()}
            for name in made:
                os.replace(self.path / name, self.out / name)
            for name in RUN_FILES:
                if name not in made:
                    try:
                        (self.out / name).unlink()
                    except FileNotFoundError:
                        pass
        self.discard()
        return ok

    def discard(self) -> None:
        import shutil
        shutil.rmtree(self.path, ignore_errors=True)


# ---------------------------------------------------------------------------- run
def run(opts: RunOptions) -> RunResult:
    """One run: plan it (every check), write into a fresh directory, publish the files
    into the output directory when the run recorded something, print the summary."""
    try:
        plan = plan_run(opts)
    except RunError as e:
        say(str(e))
        return RunResult(e.code, Path(opts.out) if opts.out else Path("."), None, str(e))
    try:
        work = Workdir(plan.out)
    except OSError as e:
        msg = f"refused: --out {plan.out}: cannot write there ({e.strerror or e})"
        say(msg)
        return RunResult(EXIT_USAGE, plan.out, None, msg)
    try:
        if plan.kind == "virtual":
            code, message, report = _run_inproc(plan, opts, work.path)
        else:
            code, message, report = _run_processes(plan, opts, work.path)
    except BaseException:
        work.discard()
        raise
    if not work.publish():
        report = None
        say(f"nothing recorded: {plan.out} is left as it was")
    if report is not None:
        from hil.results import Report
        report = Report(report)
    if report is not None and not opts.quiet:
        from hil.report import summary_lines
        for line in summary_lines(report):
            print(line)
        print(f"files: {plan.out}/report.md, report.json, plot.png, trace.log")
    return RunResult(code, plan.out, report, message)


def _header(plan: Plan, opts: RunOptions, transport: str) -> None:
    """The run and its inputs, two lines (none with quiet)."""
    if opts.quiet:
        return
    say(f"scenario {plan.sc.name} ({plan.sc.duration_s:g} s), strategy {plan.strategy or 'calibration'}, "
        f"{plan.mode}, transport {transport}, out {plan.out}")
    if plan.provenance is not None:
        say(plan.provenance.line())


def _child_argv(plan: Plan, opts: RunOptions, cfg: canbus_bus.BusConfig, work: Path) -> tuple[list, list]:
    """The TCU's and the plant's command lines."""
    tcu_argv = [sys.executable, "-m", "tcu", *cfg.argv()]
    if opts.calibration:
        tcu_argv += ["--calibration", str(opts.calibration)]
    if plan.strategy:
        tcu_argv += ["--strategy", plan.strategy]
    if opts.realtime:
        tcu_argv.append("--realtime")
    if opts.dbc:
        tcu_argv += ["--dbc", str(opts.dbc)]
    if opts.nvm:
        tcu_argv += ["--nvm", str(opts.nvm)]
    if opts.after_run is not None:
        tcu_argv += ["--after-run", f"{AFTER_RUN_MAX_S:g}"]
    plant_argv = [sys.executable, "-m", "plant", *cfg.argv(), "--scenario",
                  str(scn.resolve(opts.scenario)), "--out", str(work), "--quiet"]
    if opts.vehicle:
        plant_argv += ["--vehicle", str(opts.vehicle)]
    if opts.realtime:
        plant_argv.append("--realtime")
    if opts.echo_timeout_s is not None:
        plant_argv += ["--echo-timeout", str(opts.echo_timeout_s)]
    if opts.dbc:
        plant_argv += ["--dbc", str(opts.dbc)]
    for item in opts.sets:
        plant_argv += ["--set", str(item)]
    if opts.bus_timing:
        plant_argv += ["--bus-timing", opts.bus_timing]
    return tcu_argv, plant_argv


def _wait_ready(tcu: Child) -> None:
    """The TCU starts first; its "tcu: ready" line says its bus is open."""
    t_ready = time.monotonic()
    while not tcu.ready.wait(0.1):
        if tcu.poll() is not None:
            tcu.close()
            raise RunError(f"tcu died at start ({tcu.how()}): {tcu.last_line}", EXIT_CHILD)
        if time.monotonic() - t_ready > READY_TIMEOUT_S:
            raise RunError(f"tcu not ready within {READY_TIMEOUT_S:.0f} s", EXIT_CHILD)


def _run_processes(plan: Plan, opts: RunOptions, work: Path) -> tuple[int, str, dict | None]:
    """The TCU and the plant as child processes on a bus (a hub the runner starts, or
    vcan0), the runner recording; (code, message, report)."""
    _header(plan, opts, plan.kind)
    hub = recorder = None
    children: list[Child] = []
    code, message = EXIT_OK, ""
    t_wall0 = time.monotonic()
    interrupted = False
    try:
        cfg = plan.cfg
        if plan.kind == "hub":
            # the hub writes the trace itself (its bus tap): no recording client
            hub = Hub(opts.port, log_path=work / "hub.log", trace_path=work / "trace.log",
                      trace_channel="hub0")
            hub.start()
            cfg = hub.bus_config
            if not opts.quiet:
                say(f"hub on {hub.url}")
            if opts.realtime and hub.process is not None:
                from canbus.rtloop import boost
                boost(hub.process.pid, "hub", lambda m: say(m))   # it relays every frame
            if plan.sc.kills:        # the kill's moment needs the frames as they pass
                recorder = Recorder(canbus_bus.open_bus(cfg.interface, cfg.channel), None)
            else:
                recorder = TraceFollower(work / "trace.log")
        else:
            recorder = Recorder(canbus_bus.open_bus(cfg.interface, cfg.channel),
                                TraceWriter(work / "trace.log", channel=cfg.channel,
                                            sim_time=not opts.realtime, mf4=_mf4_path(work, opts)))
        recorder.start()
        env = _child_env(cfg, opts.extra_env)
        tcu_argv, plant_argv = _child_argv(plan, opts, cfg, work)
        from tcu.__main__ import READY_LINE
        tcu = Child("tcu", tcu_argv, env, work / "tcu.log", ready_marker=READY_LINE)
        children.append(tcu)
        _wait_ready(tcu)
        plant = Child("plant", plant_argv, env, work / "plant.log")
        children.append(plant)
        if plan.sc.kills:
            recorder.kill_plan = (plan.sc.kills[0], {"tcu": tcu, "plant": plant})
        code, message = _supervise(plant, tcu, recorder, hub, plan.sc, opts)
    except RunError as e:
        code, message = e.code, str(e)
    except canbus_bus.BusOpenError as e:
        code, message = EXIT_TRANSPORT, str(e)
    except KeyboardInterrupt:
        interrupted = True
        code, message = EXIT_INT, "interrupted (Ctrl-C): children stopped, logs flushed"
    finally:
        _stop_all(children, recorder, hub, interrupted)
    wall = time.monotonic() - t_wall0
    if message:
        say(message)
    report = _finish(work, plan, wall, code, children, opts,
                     killed=recorder.killed if recorder is not None else None)
    return code, message, report


def _stop_all(children: list[Child], recorder: Recorder | None, hub: Hub | None, interrupted: bool) -> None:
    """Children first (on Ctrl-C they got the SIGINT too: time to flush), then the
    recorder (a last drain of the bus), then the hub."""
    for c in children:
        if c.poll() is None:
            rc = c.wait(STOP_GRACE_S if interrupted else 0.0)
            if rc is None:
                c.stop()
        c.close()
    if recorder is not None:
        recorder.stop(DRAIN_S if not interrupted else 0.0)
        try:
            if recorder.bus is not None:
                recorder.bus.shutdown()
        except Exception:
            pass
    if hub is not None:
        hub.stop()               # the hub's trace is flushed and closed on its way out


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
    hook = opts.after_run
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
            if rp == 0 and rt is None and hook is not None:
                # the plant's run is over; the TCU stays on the bus for the tester until its
                # hook returns (an event, not a wall-clock wait), then it is ended
                hook(lambda: tcu.poll() is None)
                hook = None
                tcu.stop()
                continue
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
    if not progress.quiet:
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


def _bus_keys(text: str | None) -> dict | None:
    from plant import bustiming
    t = bustiming.parse(text)
    return t.as_keys() if t.active else None


def _realtime_stats(children: list[Child]) -> dict[str, dict[str, Any]]:
    """The real-time figures of each child: its ``NAME: realtime {json}`` line
    (canbus.rtloop), else the overruns of its last line."""
    import re
    from canbus.rtloop import parse_line
    out = {}
    for c in children:
        for line in c.lines:
            d = parse_line(line)
            if d is not None:
                out[c.name] = d
                continue
            m = re.search(r"(\d+) overruns, max late ([\d.]+) ms", line)
            if m and c.name not in out:
                out[c.name] = {"overruns": int(m.group(1)), "max_late_ms": float(m.group(2))}
    return out


def _finish(work: Path, plan: Plan, wall: float, code: int, children: list[Child], opts: RunOptions,
            killed: dict | None = None) -> dict | None:
    from hil import plot, report
    sc, kind, mode, strategy = plan.sc, plan.kind, plan.mode, plan.strategy
    meta = {"scenario": sc.name, "transport": kind, "mode": mode,
            "killed": killed, "child_last_lines": {c.name: c.last_line for c in children},
            "calibration": opts.calibration,
            "wall_time_s": wall, "strategy": strategy, "loop_wall_time_s": _plant_loop_wall(children),
            "exit_codes": {c.name: c.proc.returncode for c in children},
            "realtime": _realtime_stats(children) if mode == "realtime" else None,
            "bus_timing": _bus_keys(opts.bus_timing),
            "provenance": plan.provenance,
            "result": "ok" if code == EXIT_OK else f"failed (code {code})"}
    trace = work / "trace.log"
    if not trace.is_file() or trace.stat().st_size == 0:
        return None                   # nothing recorded: nothing to report (or publish)
    if kind == "hub":
        # the hub's tap stamps with its wall clock: lockstep traces go on the simulated
        # axis (and to MDF4) as the runner's own recorder writes them on SocketCAN
        from hil.trace import restamp
        restamp(trace, channel="hub0", sim_time=mode == "lockstep", mf4=_mf4_path(work, opts))
    meta["kickdown_reference"] = _kickdown_reference(sc, opts, strategy)
    try:
        r = report.write_report(work, meta, scenario=sc)
    except Exception as e:  # a report of a broken run must not hide the run's own message
        say(f"no report: {type(e).__name__}: {e}")
        return None
    _write_mdf(work, opts)
    try:
        if opts.plot:
            plot.plot_run(work, title=f"{sc.name} ({strategy or 'acl'}, {kind}, {mode})")
    except Exception as e:
        say(f"no plot: {type(e).__name__}: {e}")
    return r


def _mf4_path(out: Path, opts: RunOptions) -> Path | None:
    return out / "trace.mf4" if opts.log_format == "mf4" else None


def _write_mdf(out: Path, opts: RunOptions) -> None:
    """--log-format mf4: decoded.mf4 beside the bus's trace.mf4 (hil.mdf)."""
    if opts.log_format != "mf4":
        return
    from hil import mdf
    try:
        mdf.write_decoded(out, dbc=opts.dbc)
    except Exception as e:    # a broken run's trace must not hide the run's own message
        say(f"no decoded.mf4: {type(e).__name__}: {e}")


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


def _run_inproc(plan: Plan, opts: RunOptions, work: Path) -> tuple[int, str, dict | None]:
    """The same closed loop in this process (hil.inproc); (code, message, report)."""
    from hil import inproc, plot, report
    from plant.restbus import LockstepTimeout
    sc, strategy = plan.sc, plan.strategy
    _header(plan, opts, "virtual (one process)")
    vehicle = cal = None
    if opts.vehicle:
        from plant import params
        vehicle = params.load_vehicle(opts.vehicle)
    if opts.calibration:
        from tcu import calibration
        cal = calibration.load_calibration(opts.calibration)
    from plant import bustiming
    timing = bustiming.parse(opts.bus_timing)
    progress = Progress(opts.quiet, sc.duration_s)
    code, message = EXIT_OK, ""
    t0 = time.monotonic()
    try:
        res = inproc.run(sc, vehicle=vehicle, calibration=cal, strategy=strategy, out=work, dbc=opts.dbc,
                         mf4=opts.log_format == "mf4",
                         nvm=opts.nvm, bus_timing=timing,
                         progress=lambda k, p: progress.update(p.t, None, None, p.model.v_veh * 3.6, 0))
        wall = res.wall_time_s
    except LockstepTimeout as e:
        code, message, wall = EXIT_CHILD, str(e), time.monotonic() - t0
    except KeyboardInterrupt:
        code, message, wall = EXIT_INT, "interrupted (Ctrl-C)", time.monotonic() - t0
    progress.done()
    if message:
        say(message)
    meta = {"scenario": sc.name, "transport": "virtual",
            "mode": "lockstep", "wall_time_s": wall, "strategy": strategy, "provenance": plan.provenance,
            "bus_timing": timing.as_keys() if timing.active else None,
            "result": "ok" if code == EXIT_OK else f"failed (code {code})"}
    meta["kickdown_reference"] = _kickdown_reference(sc, opts, strategy)
    r = report.write_report(work, meta, scenario=sc)
    _write_mdf(work, opts)
    if opts.plot:
        plot.plot_run(work, title=f"{sc.name} ({strategy or 'acl'}, virtual, lockstep)")
    return code, message, r


# ------------------------------------------------------------------------ compare
COMPARE_SCENARIOS = (("acl", "full_acceleration"), ("amt", "full_acceleration_amt"),
                     ("mt", "full_acceleration_mt"))


def compare(out: str | Path | None = None, transport: str = "auto", quiet: bool = False,
            vehicle: str | None = None, calibration: str | None = None,
            allow_mismatch: bool = False, sets=()) -> int:
    from hil import plot
    out = Path(out or Path(DEFAULT_OUT) / "compare")
    out.mkdir(parents=True, exist_ok=True)
    runs, reports, worst = {}, {}, EXIT_OK
    for strat, name in COMPARE_SCENARIOS:
        res = run(RunOptions(scenario=name, strategy=strat, transport=transport, out=str(out / strat),
                             quiet=True, vehicle=vehicle, calibration=calibration,
                             allow_mismatch=allow_mismatch, sets=tuple(sets)))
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
