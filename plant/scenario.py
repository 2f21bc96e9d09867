"""Scenarios as TOML files: the driver's pedal, brake and the road grade against time,
the initial state, the TCU strategy and optional injected faults.

A scenario is data; this module only loads, validates and interpolates it. It knows
nothing of buses or processes. A bad file is refused with ``ScenarioError``, whose
message names the file, the key and the reason.

File format (all keys but ``name`` and ``duration_s`` optional)::

    name = "full_acceleration"
    description = "Fig. 8: full throttle from standstill, upshifts 1 to 4 at 3500 rpm"
    duration_s = 22.0
    strategy = "acl"              # TCU strategy override: acl | amt | mt
    targets = true                # report checks the targets of the full-acceleration test
    [initial]
    speed_kph = 0.0
    gear = 1                      # 0 neutral, 1..5
    [driver]                      # breakpoints [t_s, value], linear in between,
    pedal_pct = [[0.0, 0.0], [0.3, 100.0]]   # held before the first and after the last;
    brake_bar = [[0.0, 0.0]]                 # two points at the same time make a step
    grade_pct = [[0.0, 0.0]]                 # road grade, percent (10 = 10 % climb)
    [[faults]]
    kind = "drop"                 # bus faults: drop | crc | freeze_counter
    message = "GBX_Speeds"        # a message the plant sends
    t_start_s = 5.0
    duration_s = 0.2
    [[faults]]
    kind = "plant"                # plant-model fault through the model's hook
    name = "acl_no_pressure"      # one of plant.model.FAULTS
    t_start_s = 8.0
    duration_s = 1.0              # omit for "until the end"
    [[faults]]
    kind = "delay"                # every frame of the message sent params.delay_s late
    message = ["GBX_Speeds", "ECU_Engine1"]   # a name, a list of names, or "*" = every
    t_start_s = 5.0                            # sensor message (all but HIL_Sync)
    duration_s = 0.5
    params = { delay_s = 0.03 }   # whole cycles of 10 ms; at the end the queue is flushed
    [[faults]]
    kind = "kill"                 # the runner kills a process with SIGKILL (two processes)
    node = "tcu"                  # tcu | plant
    at_phase = "SYNC"             # when TCU_Status first shows this phase at t >= t_start_s
    t_start_s = 2.0               # (without at_phase: at t_start_s)
    [expect]                      # the reaction the run must show (hil/expect.py checks it)
    fault = "TIMEOUT_GBX_SPEEDS"  # FaultCode the TCU must raise ("NONE": it must raise none)
    detect_within_s = 0.08        # from the fault's start (a kill: the killed node's last frame)
    detect_from_fault = 0         # which [[faults]] entry starts the clock (default the first)
    detect_from_phase = "DISENGAGE"  # or: the first TCU cycle in this phase after that start
                                  # (a latent fault shows when the TCU first uses the part)
    phase = ["LIMP"]              # ShiftPhase(s) of the safe state ...
    safe_within_s = 0.05          # ... reached this long after the detection
    limp = true                   # LimpMode set in the safe state
    strategy = "amt"              # strategy in effect after the reaction (ACL fallback)
    quiet_until_s = 6.0           # no fault code before this time
    upshifts_min = 1              # completed upshifts the run must still have
    [set]                         # tolerances and conditions (plant.tolerances; --set wins)
    "acl.mu_scale" = 1.25         # e.g. the ACL's true friction 25 % above nominal
    recover_within_s = 1.5        # LIMP: back in DRIVE this long after the fault code cleared
    ecu_release_within_s = 0.08   # a killed TCU: engine back to the driver's demand ...
    acl_release_within_s = 0.3    # ... and ACL capacity under 2 Nm, from its last frame
"""
from __future__ import annotations

import bisect
import math
import tomllib
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import tolerances

SCENARIO_DIR = Path(__file__).with_name("scenarios")
DEFAULT_SCENARIO = "full_acceleration"

from canbus.cli import did_you_mean, nearest  # noqa: E402
from dbc.protocol import PLANT_MESSAGES, SENSOR_MESSAGES, STRATEGY_NAMES as STRATEGIES  # noqa: E402,F401
BUS_FAULT_KINDS = ("drop", "crc", "freeze_counter", "delay")
FAULT_KINDS = BUS_FAULT_KINDS + ("plant", "kill")
KILL_NODES = ("tcu", "plant")
# messages the plant sends: the only ones a plant-side bus fault can touch
ALL_SENSORS = "*"
MAX_DELAY_S = 1.0
SHIFT_PHASE_NAMES = ("DRIVE", "HANDOVER", "DISENGAGE", "SYNC", "ENGAGE", "RELEASE", "TORQUE_CUT",
                     "CLUTCH_OPEN", "SYNCHRONISER", "CLUTCH_CLOSE", "TORQUE_RESUME", "NEUTRAL",
                     "LAUNCH", "CREEP", "MOTORING_ASSIST", "ABORT", "LIMP")   # the DBC's ShiftPhase

MAX_DURATION_S = 3600.0
PEDAL_RANGE = (0.0, 100.0)
BRAKE_RANGE_BAR = (0.0, 200.0)
GRADE_RANGE_PCT = (-40.0, 40.0)
SPEED_RANGE_KPH = (0.0, 250.0)
GEAR_RANGE = (0, 5)

_TOP_KEYS = {"name", "description", "duration_s", "strategy", "initial", "driver", "faults", "targets",
             "expect", "set"}
_INITIAL_KEYS = {"speed_kph", "gear"}
_DRIVER_KEYS = {"pedal_pct", "brake_bar", "grade_pct"}
_FAULT_KEYS = {"kind", "message", "name", "t_start_s", "duration_s", "params", "node", "at_phase"}
_EXPECT_NUMBERS = ("detect_within_s", "safe_within_s", "quiet_until_s", "ecu_release_within_s",
                   "acl_release_within_s", "recover_within_s")
_EXPECT_KEYS = set(_EXPECT_NUMBERS) | {"fault", "detect_from_fault", "detect_from_phase", "phase",
                                       "limp", "strategy", "upshifts_min"}


class ScenarioError(ValueError):
    """A scenario file that cannot be used: names the file, the key and the reason."""

    def __init__(self, source: str, key: str, reason: str):
        self.source, self.key, self.reason = source, key, reason
        super().__init__(f"scenario {source}: key '{key}': {reason}")


@dataclass(frozen=True)
class Profile:
    """Piecewise-linear signal of time from breakpoints; held outside them."""

    times: tuple[float, ...]
    values: tuple[float, ...]

    def __call__(self, t: float) -> float:
        ts = self.times
        if t <= ts[0]:
            return self.values[0]
        if t >= ts[-1]:
            return self.values[-1]
        # rightmost breakpoint <= t: at a step (two equal times) the later value wins
        i = bisect.bisect_right(ts, t) - 1
        t0, t1 = ts[i], ts[i + 1]
        v0, v1 = self.values[i], self.values[i + 1]
        if t1 <= t0:
            return v1
        return v0 + (v1 - v0) * (t - t0) / (t1 - t0)

    def to_list(self) -> list[list[float]]:
        return [[t, v] for t, v in zip(self.times, self.values)]


@dataclass(frozen=True)
class Fault:
    kind: str                     # drop | crc | freeze_counter | delay | plant | kill
    t_start_s: float
    duration_s: float | None      # None: until the end of the run
    message: str | list | None = None   # bus faults: as written in the file
    name: str | None = None       # plant faults
    params: dict = field(default_factory=dict)
    messages: tuple[str, ...] = ()  # bus faults: the message names it touches
    node: str | None = None       # kill: tcu | plant
    at_phase: str | None = None   # kill: when the TCU first reports this ShiftPhase

    @property
    def delay_cycles(self) -> int:
        return int(round(float(self.params.get("delay_s", 0.0)) / 0.01))

    def active(self, t: float) -> bool:
        if t < self.t_start_s:
            return False
        return self.duration_s is None or t < self.t_start_s + self.duration_s

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"kind": self.kind, "t_start_s": self.t_start_s,
                             "duration_s": self.duration_s}
        if self.message is not None:
            d["message"] = self.message
        if self.name is not None:
            d["name"] = self.name
        if self.node is not None:
            d["node"] = self.node
        if self.at_phase is not None:
            d["at_phase"] = self.at_phase
        if self.params:
            d["params"] = dict(self.params)
        return d


@dataclass(frozen=True)
class Expect:
    """The reaction a fault scenario must show (None: not checked)."""
    fault: str | None = None              # FaultCode name; "NONE" = no fault may be raised
    detect_within_s: float | None = None
    detect_from_fault: int = 0
    detect_from_phase: str | None = None  # the clock starts when the TCU enters this phase
    phase: tuple[str, ...] = ()
    safe_within_s: float | None = None
    limp: bool | None = None
    strategy: str | None = None
    quiet_until_s: float | None = None
    upshifts_min: int | None = None
    ecu_release_within_s: float | None = None
    acl_release_within_s: float | None = None
    recover_within_s: float | None = None  # back in DRIVE this long after the fault cleared

    def to_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in self.__dict__.items() if v is not None and v != ()}
        if self.phase:
            d["phase"] = list(self.phase)
        return d


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    duration_s: float
    strategy: str | None
    speed0_kph: float
    gear0: int
    pedal_pct: Profile
    brake_bar: Profile
    grade_pct: Profile
    faults: tuple[Fault, ...]
    source: str = "<memory>"
    targets: bool = False         # check the full-acceleration targets (docs/hil.md)
    expect: Expect | None = None  # the expected reaction to the faults (hil/expect.py)
    settings: dict = field(default_factory=dict)   # [set]: tolerances (plant.tolerances)

    @property
    def kills(self) -> tuple[Fault, ...]:
        return tuple(f for f in self.faults if f.kind == "kill")

    # -- driver inputs in the plant model's units ---------------------------------
    def pedal(self, t: float) -> float:
        """Accelerator pedal 0..1."""
        return self.pedal_pct(t) / 100.0

    def brake_pressure_bar(self, t: float) -> float:
        return self.brake_bar(t)

    def grade_rad(self, t: float) -> float:
        return math.atan(self.grade_pct(t) / 100.0)

    @property
    def v0_mps(self) -> float:
        return self.speed0_kph / 3.6

    @property
    def n_cycles(self) -> int:
        """Number of 10 ms cycles after cycle 0."""
        return int(round(self.duration_s / 0.01))

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name, "description": self.description,
            "duration_s": self.duration_s, "strategy": self.strategy,
            "initial": {"speed_kph": self.speed0_kph, "gear": self.gear0},
            "driver": {"pedal_pct": self.pedal_pct.to_list(),
                       "brake_bar": self.brake_bar.to_list(),
                       "grade_pct": self.grade_pct.to_list()},
            "faults": [f.to_dict() for f in self.faults],
            "targets": self.targets,
            "expect": self.expect.to_dict() if self.expect is not None else None,
            "set": dict(self.settings),
            "source": self.source,
        }


# --------------------------------------------------------------------------- loading
def list_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def resolve(name_or_path: str | Path | None) -> Path:
    """A shipped scenario by name (``full_acceleration``) or a user's file by path."""
    if name_or_path is None:
        name_or_path = DEFAULT_SCENARIO
    s = str(name_or_path)
    p = Path(s)
    if p.suffix == ".toml" or "/" in s or p.exists():
        if p.is_dir():
            raise ScenarioError(s, "path", "is a directory, not a scenario file")
        if not p.is_file():
            raise ScenarioError(s, "path", "no such file")
        return p
    shipped = SCENARIO_DIR / f"{s}.toml"
    if not shipped.is_file():
        raise ScenarioError(s, "name", "no shipped scenario of that name ("
                            + did_you_mean(s, list_scenarios(), "have") + ")")
    return shipped


def load(name_or_path: str | Path | None = None) -> Scenario:
    path = resolve(name_or_path)
    source = str(path) if path.parent != SCENARIO_DIR else path.stem
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(source, "<file>", f"not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise ScenarioError(source, "<file>", f"not a text file (not UTF-8 at byte {e.start})") from None
    except OSError as e:
        raise ScenarioError(source, "<file>", f"cannot read: {e.strerror}") from None
    return from_dict(data, source=source)


def _one_of(value: Any, names) -> str:
    """"one of a, b, c" with the near one named: "one of a, b, c (did you mean 'b'?)"."""
    near = nearest(value, names)
    return "one of " + ", ".join(names) + (f" (did you mean {near!r}?)" if near else "")


class _Reader:
    """The checks of one file's values: each failure is a ScenarioError naming the file
    (``source``), the key and the reason."""

    def __init__(self, source: str):
        self.source = source

    def err(self, key: str, reason: str) -> ScenarioError:
        return ScenarioError(self.source, key, reason)

    def unknown(self, keys, allowed, prefix: str = "") -> None:
        for k in keys:
            if k not in allowed:
                raise self.err(prefix + k, "unknown key (" + did_you_mean(k, sorted(allowed)) + ")")

    def number(self, value, key: str, lo=None, hi=None) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.err(key, f"must be a number, got {type(value).__name__} {value!r}")
        v = float(value)
        if not math.isfinite(v):
            raise self.err(key, "must be finite")
        if lo is not None and v < lo:
            raise self.err(key, f"{v:g} is below the minimum {lo:g}")
        if hi is not None and v > hi:
            raise self.err(key, f"{v:g} is above the maximum {hi:g}")
        return v

    def table(self, value, key: str) -> dict:
        if not isinstance(value, dict):
            raise self.err(key, "must be a table")
        return value

    def profile(self, value, key: str, rng) -> Profile:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            v = self.number(value, key, *rng)
            return Profile((0.0,), (v,))
        if not isinstance(value, list) or not value:
            raise self.err(key, "must be a number or a non-empty list of [t_s, value] pairs")
        ts: list[float] = []
        vs: list[float] = []
        for i, pt in enumerate(value):
            k = f"{key}[{i}]"
            if not isinstance(pt, list) or len(pt) != 2:
                raise self.err(k, f"must be a pair [t_s, value], got {pt!r}")
            t = self.number(pt[0], k + " time", 0.0, MAX_DURATION_S)
            if ts and t < ts[-1]:
                raise self.err(k, f"time {t:g} s goes back (previous {ts[-1]:g} s): times must not decrease")
            ts.append(t)
            vs.append(self.number(pt[1], k + " value", *rng))
        return Profile(tuple(ts), tuple(vs))


def from_dict(data: dict[str, Any], source: str = "<memory>") -> Scenario:
    """A Scenario from a file's table, every value checked (ScenarioError otherwise)."""
    r = _Reader(source)
    if not isinstance(data, dict):
        raise r.err("<file>", "must be a TOML table")
    r.unknown(data, _TOP_KEYS)
    top = _top(data, r)
    speed0, gear0 = _initial(r.table(data.get("initial", {}), "initial"), r)
    driver = r.table(data.get("driver", {}), "driver")
    r.unknown(driver, _DRIVER_KEYS, "driver.")
    pedal = r.profile(driver.get("pedal_pct", 0.0), "driver.pedal_pct", PEDAL_RANGE)
    brake = r.profile(driver.get("brake_bar", 0.0), "driver.brake_bar", BRAKE_RANGE_BAR)
    grade = r.profile(driver.get("grade_pct", 0.0), "driver.grade_pct", GRADE_RANGE_PCT)
    faults = _faults(data.get("faults", []), r)
    expect = _expect(data["expect"], faults, r.err, r.number, r.unknown) if "expect" in data else None
    settings = _settings(data["set"], r) if "set" in data else {}
    return Scenario(speed0_kph=speed0, gear0=gear0, pedal_pct=pedal, brake_bar=brake, grade_pct=grade,
                    faults=tuple(faults), source=source, expect=expect, settings=settings, **top)


def _settings(raw: Any, r: _Reader) -> dict:
    """The [set] table: the plant's tolerance keys, each checked (plant.tolerances)."""
    if not isinstance(raw, dict):
        raise r.err("set", "must be a table of tolerance keys (plant.tolerances)")
    try:
        return tolerances.check_table(raw)
    except tolerances.ToleranceError as e:
        raise r.err("set." + e.key, str(e).split(": ", 1)[1]) from None


def _top(data: dict[str, Any], r: _Reader) -> dict[str, Any]:
    """name, description, duration_s, targets, strategy."""
    name = data.get("name")
    if not isinstance(name, str) or not name.strip():
        raise r.err("name", "required, a non-empty string")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise r.err("description", "must be a string")
    if "duration_s" not in data:
        raise r.err("duration_s", "required")
    duration = r.number(data["duration_s"], "duration_s", 0.01, MAX_DURATION_S)
    targets = data.get("targets", False)
    if not isinstance(targets, bool):
        raise r.err("targets", f"must be true or false, got {targets!r}")
    strategy = data.get("strategy")
    if strategy is not None and strategy not in STRATEGIES:
        raise r.err("strategy", f"{strategy!r} is not {_one_of(strategy, STRATEGIES)}")
    return {"name": name.strip(), "description": description, "duration_s": duration,
            "targets": targets, "strategy": strategy}


def _initial(initial: dict[str, Any], r: _Reader) -> tuple[float, int]:
    """[initial]: the speed and the gear at t = 0."""
    r.unknown(initial, _INITIAL_KEYS, "initial.")
    speed0 = r.number(initial.get("speed_kph", 0.0), "initial.speed_kph", *SPEED_RANGE_KPH)
    gear0 = initial.get("gear", 1)
    if isinstance(gear0, bool) or not isinstance(gear0, int):
        raise r.err("initial.gear", f"must be an integer 0..5, got {gear0!r}")
    if not GEAR_RANGE[0] <= gear0 <= GEAR_RANGE[1]:
        raise r.err("initial.gear", f"{gear0} is not a gear (0 neutral, 1..5)")
    return speed0, gear0


def _faults(raw: Any, r: _Reader) -> list[Fault]:
    """[[faults]]: each entry by its kind; at most one kill."""
    if not isinstance(raw, list):
        raise r.err("faults", "must be an array of tables ([[faults]])")
    faults = [_fault(i, fr, r) for i, fr in enumerate(raw)]
    if sum(1 for f in faults if f.kind == "kill") > 1:
        raise r.err("faults", "at most one kind = \"kill\" per scenario")
    return faults


def _fault(i: int, fr: Any, r: _Reader) -> Fault:
    p = f"faults[{i}]."
    if not isinstance(fr, dict):
        raise r.err(f"faults[{i}]", "must be a table")
    r.unknown(fr, _FAULT_KEYS, p)
    kind = fr.get("kind")
    if kind not in FAULT_KINDS:
        raise r.err(p + "kind", f"{kind!r} is not {_one_of(kind, FAULT_KINDS)}")
    if "t_start_s" not in fr:
        raise r.err(p + "t_start_s", "required")
    t0 = r.number(fr["t_start_s"], p + "t_start_s", 0.0, MAX_DURATION_S)
    dur = fr.get("duration_s")
    if dur is not None:
        dur = r.number(dur, p + "duration_s", 0.0, MAX_DURATION_S)
    params = fr.get("params", {})
    if not isinstance(params, dict):
        raise r.err(p + "params", "must be a table")
    message, fname, node, at_phase = fr.get("message"), fr.get("name"), fr.get("node"), fr.get("at_phase")
    messages: tuple[str, ...] = ()
    if kind != "kill":
        for key, v in (("node", node), ("at_phase", at_phase)):
            if v is not None:
                raise r.err(p + key, "only for kind = \"kill\"")
    if kind in BUS_FAULT_KINDS:
        messages = _bus_fault(kind, message, fname, params, p, r)
    elif kind == "plant":
        if not isinstance(fname, str) or not fname:
            raise r.err(p + "name", "required for kind = \"plant\": the model's fault name")
        if message is not None:
            raise r.err(p + "message", "only for bus faults (" + ", ".join(BUS_FAULT_KINDS) + ")")
    else:
        _kill(message, fname, node, at_phase, dur, params, p, r)
    return Fault(kind=kind, t_start_s=t0, duration_s=dur, message=message, name=fname, params=dict(params),
                 messages=messages, node=node, at_phase=at_phase)


def _bus_fault(kind: str, message: Any, fname: Any, params: dict, p: str, r: _Reader) -> tuple[str, ...]:
    """A bus fault's messages (a name, a list, "*"), and the parameters of a delay."""
    if message == ALL_SENSORS:
        messages = SENSOR_MESSAGES
    elif isinstance(message, str):
        messages = (message,)
    elif isinstance(message, list) and message and all(isinstance(m, str) for m in message):
        messages = tuple(message)
    else:
        raise r.err(p + "message", f"required for kind = {kind!r}: a message name, a list of "
                    f"names or \"*\" (every sensor message), got {message!r}")
    for m in messages:
        if m not in PLANT_MESSAGES:
            raise r.err(p + "message", f"{m!r} is not a message the plant sends "
                        f"({did_you_mean(m, PLANT_MESSAGES, 'one of')})")
    if len(set(messages)) != len(messages):
        raise r.err(p + "message", "a message is listed twice")
    if fname is not None:
        raise r.err(p + "name", "only for kind = \"plant\"")
    if kind == "delay":
        r.unknown(params, {"delay_s"}, p + "params.")
        if "delay_s" not in params:
            raise r.err(p + "params.delay_s", "required for kind = \"delay\"")
        dl = r.number(params["delay_s"], p + "params.delay_s", 0.01, MAX_DELAY_S)
        if abs(dl / 0.01 - round(dl / 0.01)) > 1e-6:
            raise r.err(p + "params.delay_s", f"{dl:g} s is not a whole number of 10 ms cycles")
        if "HIL_Sync" in messages:
            raise r.err(p + "message", "HIL_Sync cannot be delayed (it is the lockstep clock)")
    elif params:
        raise r.err(p + "params", f"kind = {kind!r} takes no parameters")
    return messages


def _kill(message: Any, fname: Any, node: Any, at_phase: Any, dur: Any, params: dict, p: str,
          r: _Reader) -> None:
    """A kill names its node (and optionally the phase), nothing else."""
    for key, v in (("message", message), ("name", fname)):
        if v is not None:
            raise r.err(p + key, "not for kind = \"kill\" (it has node and at_phase)")
    if node not in KILL_NODES:
        raise r.err(p + "node", f"{node!r} is not {_one_of(node, KILL_NODES)}")
    if at_phase is not None and at_phase not in SHIFT_PHASE_NAMES:
        raise r.err(p + "at_phase", f"{at_phase!r} is not a ShiftPhase ({', '.join(SHIFT_PHASE_NAMES)})")
    if dur is not None:
        raise r.err(p + "duration_s", "a kill has no duration")
    if params:
        raise r.err(p + "params", "kind = \"kill\" takes no parameters")


def with_settings(sc: Scenario, sets) -> Scenario:
    """The scenario with command-line ``--set KEY=VALUE`` items over its [set] table;
    a bad item raises plant.tolerances.ToleranceError (one line naming the key)."""
    extra = tolerances.parse_sets(sets)
    if not extra:
        return sc
    return dataclasses.replace(sc, settings={**sc.settings, **extra})


def _expect(raw: Any, faults: list[Fault], err, number, unknown) -> Expect:
    from dbc.enums import FaultCode
    if not isinstance(raw, dict):
        raise err("expect", "must be a table")
    unknown(raw, _EXPECT_KEYS, "expect.")
    kw: dict[str, Any] = {}
    fault = raw.get("fault")
    if fault is not None:
        if not isinstance(fault, str) or fault not in FaultCode.__members__:
            raise err("expect.fault", f"{fault!r} is not a FaultCode ({', '.join(FaultCode.__members__)})")
        kw["fault"] = fault
    for key in _EXPECT_NUMBERS:
        if key in raw:
            kw[key] = number(raw[key], "expect." + key, 0.0, MAX_DURATION_S)
    if "detect_from_fault" in raw:
        i = raw["detect_from_fault"]
        if isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < len(faults):
            raise err("expect.detect_from_fault", f"{i!r} is not the index of a [[faults]] entry "
                      f"(0..{len(faults) - 1})")
        kw["detect_from_fault"] = i
    if "detect_from_phase" in raw:
        x = raw["detect_from_phase"]
        if x not in SHIFT_PHASE_NAMES:
            raise err("expect.detect_from_phase", f"{x!r} is not a ShiftPhase ({', '.join(SHIFT_PHASE_NAMES)})")
        kw["detect_from_phase"] = x
    if "upshifts_min" in raw:
        n = raw["upshifts_min"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise err("expect.upshifts_min", f"must be a non-negative integer, got {n!r}")
        kw["upshifts_min"] = n
    if "phase" in raw:
        ph = raw["phase"]
        ph = [ph] if isinstance(ph, str) else ph
        if not isinstance(ph, list) or not ph or not all(isinstance(x, str) for x in ph):
            raise err("expect.phase", "must be a ShiftPhase name or a list of names")
        for x in ph:
            if x not in SHIFT_PHASE_NAMES:
                raise err("expect.phase", f"{x!r} is not a ShiftPhase ({', '.join(SHIFT_PHASE_NAMES)})")
        kw["phase"] = tuple(ph)
    if "limp" in raw:
        if not isinstance(raw["limp"], bool):
            raise err("expect.limp", f"must be true or false, got {raw['limp']!r}")
        kw["limp"] = raw["limp"]
    if "strategy" in raw:
        if raw["strategy"] not in STRATEGIES:
            raise err("expect.strategy", f"{raw['strategy']!r} is not {_one_of(raw['strategy'], STRATEGIES)}")
        kw["strategy"] = raw["strategy"]
    e = Expect(**kw)
    if e.fault not in (None, "NONE") and e.detect_within_s is None:
        raise err("expect.detect_within_s", f"required with fault = {e.fault!r}")
    if (e.phase or e.limp is not None) and e.safe_within_s is None:
        raise err("expect.safe_within_s", "required with phase or limp")
    if (e.ecu_release_within_s is not None or e.acl_release_within_s is not None) and \
            not any(f.kind == "kill" and f.node == "tcu" for f in faults):
        raise err("expect", "ecu_release_within_s and acl_release_within_s need a kill of the tcu")
    if e.recover_within_s is not None and "LIMP" not in e.phase:
        raise err("expect.recover_within_s", "only with phase = \"LIMP\" (recovery from a healed message fault)")
    if e.detect_within_s is not None and not faults:
        raise err("expect.detect_within_s", "needs a [[faults]] entry to start the clock")
    return e
