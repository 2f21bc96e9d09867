"""The closed loop in ONE process on an in-process bus: ``canbus.bus.LocalBus`` by default
(python-can ``virtual``'s behaviour without its per-receiver deepcopy), or python-can's
own ``virtual`` (``bus="virtual"``); both give the same trace, frame for frame.

Same node classes and the same lockstep protocol as the two-process bench (the plant's
``PlantNode`` / ``LockstepMaster``, the TCU's ``TcuNode`` / ``LockstepFollower``), only
interleaved in one thread instead of blocking in two processes: the virtual bus hands a
sent frame to the other buses' queues at once, so each half can be pumped without a
wait. For fast tests and benchmarks; ``hil run --transport virtual`` uses it too.
"""
from __future__ import annotations

import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import can

from plant.scenario import Scenario
from hil.trace import TraceWriter


@dataclass
class InprocResult:
    sim_time_s: float
    wall_time_s: float
    cycles: int
    plant: Any = field(repr=False)
    tcu: Any = field(repr=False)
    trace_path: Path | None = None


def run(scenario: Scenario, vehicle: Any = None, calibration: Any = None,
        strategy: str | None = None, out: str | Path | None = None,
        progress: Callable[[int, Any], None] | None = None,
        record: bool = True, bus: str = "local", dbc: str | Path | None = None,
        mf4: bool = False, nvm: str | Path | None = None, bus_timing: Any = None) -> InprocResult:
    """Run ``scenario`` to its end; with ``out``, write trace.log, plant.csv and
    events.json there (the report is made by the caller). ``bus``: "virtual" (python-can)
    or "local" (``canbus.bus.LocalBus``: the same behaviour, a quarter of the cost). ``dbc``:
    a DBC file for both nodes instead of dbc/aclamt.dbc (it must match the contract).
    ``nvm``: the TCU runs its diagnostic server and keeps its fault memory in this file
    (tcu.uds; without it the TCU has no diagnostic server here, as before).
    The trace is stamped with simulated time; ``mf4``: the bus also as DIR/trace.mf4.
    ``bus_timing``: a ``plant.bustiming.BusTiming`` (the age of the frames, the
    commands' delay) instead of the classic lockstep's zeros."""
    from plant.restbus import PlantNode, LockstepMaster, LockstepTimeout, TCU_FRAMES
    from tcu.node import TcuNode, LockstepFollower

    from dbc.codec import Codec
    plant = PlantNode(scenario, vehicle=vehicle, codec=Codec(dbc), bus_timing=bus_timing)
    diag = None
    if nvm is not None:
        from tcu.uds.ecu import DiagEcu
        diag = DiagEcu(nvm, calibration)
    tcu = TcuNode(calibration, strategy=strategy or scenario.strategy, codec=Codec(dbc), diag=diag)
    channel = f"hil-inproc-{uuid.uuid4().hex[:8]}"
    if bus == "local":
        from canbus.bus import LocalBus

        def make():
            return LocalBus(channel=channel)
    elif bus == "virtual":
        def make():
            return can.Bus(interface="virtual", channel=channel)
    else:
        raise ValueError(f"bus {bus!r}: virtual or local")
    pbus, tbus = make(), make()
    rbus = make() if (out is not None and record) else None
    out_dir = Path(out) if out is not None else None
    writer = None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        if rbus is not None:
            writer = TraceWriter(out_dir / "trace.log", channel="virtual0", sim_time=True,
                                 mf4=(out_dir / "trace.mf4") if mf4 else None)
    if out_dir is not None:
        plant.stream_truth(out_dir)              # plant.csv as the run goes: flat memory
    master = LockstepMaster(plant, pbus)
    follower = LockstepFollower(tcu, tbus)

    def drain_recorder():
        if rbus is None:
            return
        m = rbus.recv(0)
        while m is not None:
            writer.write(m)
            m = rbus.recv(0)

    t0 = time.monotonic()
    k = -1
    try:
        for k in range(scenario.n_cycles + 1):
            master.send_all(plant.frames(k))
            follower.pump(0)
            pending = set(TCU_FRAMES)
            master.poll(k, pending, 0)
            if pending:
                raise LockstepTimeout(f"TCU did not answer HIL_Sync StepCounter={k} "
                                      f"(missing: {', '.join(sorted(pending))})")
            drain_recorder()
            if progress is not None:
                progress(k, plant)
        pbus.send(plant.stop_frame())
        follower.pump(0)
        drain_recorder()
    finally:
        if diag is not None:
            diag.close()
        wall = time.monotonic() - t0
        if writer is not None:
            writer.close()
        if out_dir is not None:
            plant.write_truth(out_dir)
        for b in (pbus, tbus, rbus):
            if b is not None:
                b.shutdown()
    return InprocResult(sim_time_s=plant.t, wall_time_s=wall, cycles=k + 1, plant=plant, tcu=tcu,
                        trace_path=(out_dir / "trace.log") if writer is not None else None)


def main(argv: list[str] | None = None) -> int:
    """``python -m hil.inproc [SCENARIO] [--repeat N] [--out DIR]``: run the closed loop
    in one process and print simulated time over wall time (a benchmark of plant, codec
    and TCU together, without any transport)."""
    from canbus import cli
    from plant import scenario as scn
    ap = cli.ArgumentParser(prog="python -m hil.inproc", description=main.__doc__)
    ap.add_argument("scenario", nargs="?", default=None,
                    help="shipped scenario name or TOML path (default full_acceleration)")
    ap.add_argument("--repeat", type=cli.positive_int, default=3, help="runs to time (default 3; the best counts)")
    ap.add_argument("--out", type=cli.out_dir, default=None, help="also write trace.log, plant.csv, events.json")
    ap.add_argument("--bus", choices=("virtual", "local"), default="local",
                    help="local: canbus.bus.LocalBus (default); virtual: python-can's virtual bus")
    args = ap.parse_args(argv)
    try:
        sc = scn.load(args.scenario)
    except scn.ScenarioError as e:
        print(f"hil.inproc: refused: {e}")
        return 1
    walls = []
    for i in range(args.repeat):
        res = run(sc, out=args.out if i == 0 else None, bus=args.bus)
        walls.append(res.wall_time_s)
    best = min(walls)
    print(f"{sc.name} on {args.bus}: {res.cycles} cycles, {res.sim_time_s:.2f} s simulated; wall best {best:.3f} s, "
          f"median {sorted(walls)[len(walls) // 2]:.3f} s over {len(walls)} runs; "
          f"{res.sim_time_s / best:.1f} x real time, {best / res.cycles * 1e3:.3f} ms per 10 ms cycle")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
