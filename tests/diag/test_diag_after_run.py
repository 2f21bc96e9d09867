"""The TCU's after-run (tcu --after-run, tcu.node.after_run): after the plant's STOP it
stays on the bus for a tester, with only the diagnostic server running, and the bench's
tester reads the fault memory of the run's last cycles there (RunOptions.after_run)."""
import uuid

import can

from canbus.bus import LocalBus
from dbc import diag
from hil import runner
from plant import scenario as scn
from tcu.node import after_run
from tcu.uds import dtc as M

import diag_helpers as h


def _sf(payload: bytes) -> can.Message:
    data = bytes((len(payload),)) + payload
    return can.Message(arbitration_id=diag.TCU_REQUEST_ID, is_extended_id=False,
                       data=data.ljust(8, bytes((diag.PADDING,))))


def test_after_run_answers_a_buffered_request_and_sends_no_control_frame():
    node, _, _ = h.run(scn.load("fault_crc"))          # a run that left its DTC
    want = M.BY_FAULT[int(M.F.E2E_ECU_ENGINE1)].number
    assert node.diag.memory.record(want).status & M.CDTC
    channel = f"after-{uuid.uuid4().hex[:8]}"
    tcu_bus, tester = LocalBus(channel=channel), LocalBus(channel=channel)
    try:
        tester.send(_sf(bytes.fromhex("1902AF")))       # sent before the after-run began
        n = after_run(node, tcu_bus, 0.05, t0_sim=6.0)
        got = []
        m = tester.recv(0)
        while m is not None:
            got.append(m)
            m = tester.recv(0)
    finally:
        tcu_bus.shutdown()
        tester.shutdown()
    assert n >= 1
    assert got and all(m.arbitration_id == diag.TCU_RESPONSE_ID for m in got), \
        [hex(m.arbitration_id) for m in got]             # the server's answer only: no command frame
    sf = bytes(got[0].data)
    assert sf[0] >> 4 == 0 and sf[1:3] == bytes.fromhex("5902")      # positive, single frame
    dtcs = {int.from_bytes(sf[4 + 4 * i:7 + 4 * i], "big") for i in range((sf[0] - 2) // 4)}
    assert want in dtcs, (hex(want), [hex(d) for d in dtcs])


def test_after_run_without_a_diagnostic_server_or_time_does_nothing():
    node, _, _ = h.run(scn.load("one_upshift"), diag_on=False, n_cycles=3)
    bus = LocalBus(channel=f"after-{uuid.uuid4().hex[:8]}")
    try:
        assert after_run(node, bus, 1.0) == 0
    finally:
        bus.shutdown()


def test_the_runner_holds_the_tcu_for_the_tester_hook_then_ends_it_cleanly(tmp_path):
    """On the hub: the hook is called once, after the plant's end, with the TCU still
    alive; the TCU then ends with exit 0 and says so; the run passes as without it."""
    calls = []

    def hook(tcu_alive):
        calls.append(tcu_alive())

    res = runner.run(runner.RunOptions(scenario="fault_crc", transport="hub", out=str(tmp_path / "r"),
                                       quiet=True, after_run=hook))
    assert res.code == runner.EXIT_OK, res.message
    assert calls == [True]
    log = (tmp_path / "r" / "tcu.log").read_text()
    assert "plant sent STOP" in log and "after-run ended by SIGTERM" in log, log[-600:]
    assert res.report["exit_codes"]["tcu"] == 0
