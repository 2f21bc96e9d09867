"""``python -m tools.diag``: a UDS tester (udsoncan over can-isotp) for the TCU.

    python -m tools.diag --interface remote --channel ws://127.0.0.1:54701/ dtc
    python -m tools.diag ... dtc --all              # every DTC, untested ones too
    python -m tools.diag ... clear [P1710-92]
    python -m tools.diag ... read F190 0100 "vehicle speed"
    python -m tools.diag ... write F190 WVWZZZ1JZXW000001
    python -m tools.diag ... routine 0203 [--results]
    python -m tools.diag ... routine 0202 [--results | --stop]   (learn the clutch touch point)
    python -m tools.diag ... session extended
    python -m tools.diag ... reset [hard|soft]

The bus comes from --interface / --channel / --bitrate / --can-context (else
$CAN_INTERFACE / $CAN_CHANNEL, ~/.canrc), as for ``tcu`` and ``plant`` (canbus.cli). ``write`` and ``routine`` open the extended session and unlock
SecurityAccess level 1 first (the key function of tcu/uds/security.py). The TCU answers
while it runs: in lockstep while the plant steps it.

Exit codes: 0 done, 1 the TCU refused (its negative response named), 2 a wrong
argument (one line), 3 no bus or no answer.
"""
from __future__ import annotations

import sys
from typing import Any

from canbus import cli

EXIT_OK, EXIT_REFUSED, EXIT_USAGE, EXIT_BUS = 0, 1, 2, 3
TIMEOUT_S = 2.0
ROUTINE_TIME_S = 30.0
"""Added to the request timeout for routine 0202 (calibration adaptation.routine_time_max
is 8 s of the TCU's clock; response pending 0x78 comes every 2 s meanwhile)."""
DEFAULT_MASK = 0xAF     # TF, TFTOC, pending, confirmed, TFSLC, WIR: what failed since the last clear


class Refused(Exception):
    """The TCU answered a negative response."""


class NoAnswer(Exception):
    pass


def _hex_byte(text: str) -> int:
    import argparse
    try:
        v = int(text, 16)
    except ValueError:
        v = -1
    if not 0 <= v <= 0xFF:
        raise argparse.ArgumentTypeError(f"{text!r} is not a hex byte (00..FF)")
    return v


def build_parser() -> cli.ArgumentParser:
    p = cli.ArgumentParser(prog="python -m tools.diag", description="UDS tester for the ACL-AMT TCU")
    cli.add_bus_arguments(p)
    p.add_argument("--timeout", type=cli.positive_float, default=TIMEOUT_S,
                   help=f"seconds to wait for an answer (default {TIMEOUT_S:g})")
    sub = p.add_subparsers(dest="verb", required=True, metavar="VERB")
    d = sub.add_parser("dtc", help="the fault memory: DTCs, status bits, snapshot, counters")
    d.add_argument("--all", action="store_true", help="every DTC (status mask 0xFF)")
    d.add_argument("--mask", type=_hex_byte, default=None, help="status mask, hex (default AF)")
    c = sub.add_parser("clear", help="ClearDiagnosticInformation (all, or one DTC)")
    c.add_argument("dtc", nargs="?", default=None, help="e.g. P1710-92 (default all)")
    r = sub.add_parser("read", help="ReadDataByIdentifier")
    r.add_argument("did", nargs="+", help="hex (F190) or name ('vehicle speed')")
    w = sub.add_parser("write", help="WriteDataByIdentifier (extended session, unlocked)")
    w.add_argument("did", help="the data identifier: hex (F190) or name")
    w.add_argument("value", help="the new value, in the identifier's unit or text")
    ro = sub.add_parser("routine", help="RoutineControl start (extended session, unlocked)")
    ro.add_argument("rid", help="hex: 0201 reset adaptation, 0202 learn the clutch touch point, "
                    "0203 bus check")
    how = ro.add_mutually_exclusive_group()
    how.add_argument("--results", action="store_true", help="request the results instead of starting")
    how.add_argument("--stop", action="store_true", help="stop the routine (0202: the clutch opens)")
    s = sub.add_parser("session", help="DiagnosticSessionControl")
    s.add_argument("name", choices=("default", "extended", "programming"), help="the session to enter")
    rs = sub.add_parser("reset", help="ECUReset (at standstill)")
    rs.add_argument("kind", nargs="?", choices=("hard", "soft"), default="hard",
                    help="hard (default) or soft reset")
    return p


# ------------------------------------------------------------------ the udsoncan side
def _did_codecs() -> dict:
    from udsoncan import DidCodec
    from tcu.uds import dids as D

    def make(did):
        class Codec(DidCodec):
            def encode(self, value: Any) -> bytes:
                return did.encode(value)

            def decode(self, raw: bytes) -> Any:
                return did.text(bytes(raw))

            def __len__(self) -> int:
                return did.size
        return Codec()
    return {n: make(d) for n, d in D.DIDS.items()}


def _security_algo(level, seed, params=None):
    from tcu.uds.security import key_of
    return key_of(bytes(seed))


def client_config(timeout: float) -> dict:
    from udsoncan.configs import default_client_config
    cfg = dict(default_client_config)
    cfg.update({
        "data_identifiers": _did_codecs(), "extended_data_size": 1, "dtc_snapshot_did_size": 2,
        "security_algo": _security_algo, "request_timeout": timeout + 6.0,
        "p2_timeout": timeout, "p2_star_timeout": max(timeout, 6.0), "use_server_timing": False,
        "exception_on_negative_response": True, "exception_on_invalid_response": True,
        "exception_on_unexpected_response": True,
    })
    return cfg


def open_client(interface: str | None, channel: str | None, timeout: float, bitrate: int | None = None,
                context: str | None = None):
    import isotp
    from udsoncan.client import Client
    from udsoncan.connections import PythonIsoTpConnection
    from dbc import diag
    from canbus.bus import open_bus
    bus = open_bus(interface, channel, bitrate, context=context)
    addr = isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=diag.TCU_RESPONSE_ID,
                         txid=diag.TCU_REQUEST_ID)
    link = _BusLink(bus)
    stack = isotp.TransportLayer(rxfn=link.rx, txfn=link.tx, address=addr, params={
        "tx_padding": diag.PADDING, "tx_data_min_length": 8, "blocksize": 0, "stmin": 0,
        "rx_flowcontrol_timeout": int(timeout * 1000), "rx_consecutive_frame_timeout": int(timeout * 1000)})
    conn = PythonIsoTpConnection(stack)
    client = Client(conn, config=client_config(timeout))
    client.bus_link = link
    return bus, client


class _BusLink:
    """can-isotp's rxfn / txfn on a python-can bus (isotp.CanStack's job), except that a
    bus that dies (the hub ends) is remembered and said once, not a traceback in
    can-isotp's thread."""

    def __init__(self, bus):
        self.bus = bus
        self.error: BaseException | None = None

    def rx(self, timeout: float):
        import isotp
        if self.error is not None:
            return None
        try:
            m = self.bus.recv(timeout)
        except Exception as e:      # noqa: BLE001 - any bus failure ends the conversation
            self.error = e
            return None
        if m is None or m.is_error_frame or m.is_remote_frame:
            return None
        return isotp.CanMessage(arbitration_id=m.arbitration_id, data=bytes(m.data), dlc=m.dlc,
                                extended_id=m.is_extended_id, is_fd=m.is_fd, bitrate_switch=m.bitrate_switch)

    def tx(self, msg) -> None:
        import can
        if self.error is not None:
            return
        try:
            self.bus.send(can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                                      is_extended_id=msg.is_extended_id, is_fd=msg.is_fd,
                                      bitrate_switch=msg.bitrate_switch))
        except Exception as e:      # noqa: BLE001
            self.error = e


def quiet_logs() -> None:
    """udsoncan and can-isotp log their errors; ours say them once, in one line."""
    import logging
    for name in ("UdsClient", "Connection", "isotp"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


def poll_dtcs(interface: str, channel: str, running, period_s: float = 0.1,
              mask: int = DEFAULT_MASK, read_done=None) -> dict[int, int]:
    """Read the DTCs by ``mask`` every ``period_s`` while ``running()``, reconnecting when
    the bus or the TCU is not there (yet, or any more); {DTC number: last status seen}.
    ``read_done(t_sent)``: called after each answered read with the monotonic time its
    request went out."""
    import time
    from udsoncan import exceptions as X
    from canbus.bus import BusOpenError
    quiet_logs()
    seen: dict[int, int] = {}
    while running():
        try:
            bus, client = open_client(interface, channel, 1.0)
        except BusOpenError:
            time.sleep(period_s)
            continue
        try:
            with client:
                while running():
                    t0 = time.monotonic()
                    for dtc in client.get_dtc_by_status_mask(mask).service_data.dtcs:
                        seen[dtc.id] = dtc.status.get_byte_as_int()
                    if read_done is not None:
                        read_done(t0)
                    time.sleep(max(0.0, period_s - (time.monotonic() - t0)))
        except (X.TimeoutException, X.NegativeResponseException, X.InvalidResponseException,
                X.UnexpectedResponseException, OSError):
            time.sleep(period_s)
        finally:
            try:
                bus.shutdown()
            except Exception:
                pass
    return seen


# ------------------------------------------------------------------ the verbs
def _unlock(client) -> None:
    client.change_session(3)
    client.unlock_security_access(1)


def _status_text(status: int) -> str:
    from tcu.uds import dtc as M
    return " ".join(M.status_names(status)) or "-"


def do_dtc(client, args, out) -> None:
    from tcu.uds import dids as D, dtc as M
    mask = 0xFF if args.all else (args.mask if args.mask is not None else DEFAULT_MASK)
    resp = client.get_dtc_by_status_mask(mask)
    dtcs = resp.service_data.dtcs
    out(f"{len(dtcs)} DTC(s) matching status mask {mask:#04x}")
    for dtc in dtcs:
        num, st = dtc.id, dtc.status.get_byte_as_int()
        d = M.BY_NUMBER.get(num)
        out(f"{M.dtc_code(num)}  {d.name if d else 'unknown DTC'}  status {st:#04x}: {_status_text(st)}")
        if not st & M.TFSLC:
            continue
        ext = client.get_dtc_extended_data_by_dtc_number(num, 0xFF, data_size=1).service_data.dtcs
        if ext and ext[0].extended_data:
            parts = []
            for e in ext[0].extended_data:
                v = e.raw_data[0]
                if e.record_number == M.EXT_FDC:
                    v = v - 256 if v > 127 else v
                parts.append(f"{M.EXT_RECORDS.get(e.record_number, e.record_number)} {v}")
            out("    " + "; ".join(parts))
        snap = client.get_dtc_snapshot_by_dtc_number(num, M.SNAPSHOT_RECORD).service_data.dtcs
        for s in (snap[0].snapshots if snap else []):
            name = D.DIDS[s.did].name if s.did in D.DIDS else f"{s.did:#06x}"
            out(f"    snapshot {s.record_number:#04x}: {name} = {s.data}")


def do_clear(client, args, out) -> None:
    from tcu.uds import dtc as M
    group = 0xFFFFFF
    if args.dtc:
        try:
            group = M.dtc_number(args.dtc.upper())
        except (ValueError, IndexError):
            raise ValueError(f"DTC {args.dtc!r} is not of the form P1710-92") from None
    client.clear_dtc(group)
    out("cleared " + ("all DTCs" if group == 0xFFFFFF else M.dtc_code(group)))


def do_read(client, args, out) -> None:
    from tcu.uds import dids as D
    nums = [D.did_from_text(t) for t in args.did]
    for n in nums:
        if n not in D.DIDS:
            raise ValueError(f"DID {n:04X} is not one of the TCU's (docs/diag.md)")
    resp = client.read_data_by_identifier(nums)
    for n in nums:
        out(f"{n:04X}  {D.DIDS[n].name}: {resp.service_data.values[n]}")


def do_write(client, args, out) -> None:
    from tcu.uds import dids as D
    n = D.did_from_text(args.did)
    d = D.DIDS.get(n)
    if d is None or not d.writable:
        raise ValueError(f"DID {n:04X} is not writable (writable: "
                         f"{', '.join(f'{x.number:04X} {x.name}' for x in D.DIDS.values() if x.writable)})")
    _unlock(client)
    client.write_data_by_identifier(n, args.value)
    out(f"wrote {n:04X} {d.name} = {args.value}")


def do_routine(client, args, out) -> None:
    from tcu.uds import server as S
    try:
        rid = int(args.rid, 16)
    except ValueError:
        raise ValueError(f"routine {args.rid!r} is not a hex number") from None
    _unlock(client)
    if args.results:
        resp = client.routine_control(rid, 3)
    elif args.stop:
        resp = client.routine_control(rid, 2)
    else:
        if rid == S.RID_LEARN_TOUCH:           # seconds of 0x78: the whole procedure may take
            client.set_config("request_timeout", client.config["request_timeout"] + ROUTINE_TIME_S)
        resp = client.start_routine(rid)
    data = bytes(resp.service_data.routine_status_record or b"")
    verb = "results" if args.results else "stopped" if args.stop else "done"
    out(f"routine {rid:04X} ({S.ROUTINES.get(rid, 'unknown')}): {verb}")
    if rid == S.RID_LEARN_TOUCH and len(data) == 3:
        from tcu import adaptation
        out(f"    status: {adaptation.TOUCH_STATUS.get(data[0], 'unknown')} ({data[0]})")
        out(f"    clutch touch offset: {int.from_bytes(data[1:3], 'big', signed=True) / 100.0:.2f} Nm")
    elif rid == S.RID_BUS_CHECK and len(data) == 5:
        from tcu.types import RX_MESSAGES
        for name, v in zip(RX_MESSAGES, data):
            out(f"    {name}: valid in {v} of {S.BUS_CHECK_CYCLES} cycles")
    elif data:
        out(f"    status record {data.hex()}")


def do_session(client, args, out) -> None:
    code = {"default": 1, "programming": 2, "extended": 3}[args.name]
    resp = client.change_session(code)
    out(f"session {args.name}: P2 {resp.service_data.p2_server_max * 1e3:.0f} ms, "
        f"P2* {resp.service_data.p2_star_server_max:.1f} s")


def do_reset(client, args, out) -> None:
    kind = {"hard": 1, "soft": 3}[args.kind]
    if kind == 3:
        client.change_session(3)
    client.ecu_reset(kind)
    out(f"ECU reset ({args.kind})")


VERBS = {"dtc": do_dtc, "clear": do_clear, "read": do_read, "write": do_write,
         "routine": do_routine, "session": do_session, "reset": do_reset}


def main(argv: list[str] | None = None, out=print) -> int:
    args = build_parser().parse_args(argv)
    prog = "tools.diag"
    quiet_logs()
    from canbus.bus import BusOpenError
    try:
        bus, client = open_client(args.interface, args.channel, args.timeout, args.bitrate, args.can_context)
    except BusOpenError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return EXIT_BUS
    from udsoncan import exceptions as X
    from tcu.uds.server import NRC_NAMES
    code = EXIT_OK
    try:
        with client:
            VERBS[args.verb](client, args, out)
    except ValueError as e:
        print(f"{prog} {args.verb}: {cli.one_line(e)}", file=sys.stderr)
        code = EXIT_USAGE
    except X.NegativeResponseException as e:
        r = e.response
        print(f"{prog} {args.verb}: the TCU refused {r.service.get_name()}: NRC {r.code:#04x} "
              f"{NRC_NAMES.get(r.code, r.code_name)}", file=sys.stderr)
        code = EXIT_REFUSED
    except X.TimeoutException as e:
        dead = getattr(client, "bus_link", None) and client.bus_link.error
        if dead:
            print(f"{prog} {args.verb}: the bus failed: {cli.one_line(dead)}", file=sys.stderr)
        else:
            print(f"{prog} {args.verb}: no answer from the TCU ({cli.one_line(e)}); is it running "
                  f"(in lockstep: is the plant stepping)?", file=sys.stderr)
        code = EXIT_BUS
    except (X.InvalidResponseException, X.UnexpectedResponseException) as e:
        print(f"{prog} {args.verb}: bad answer from the TCU: {cli.one_line(e)}", file=sys.stderr)
        code = EXIT_REFUSED
    finally:
        try:
            bus.shutdown()
        except Exception:
            pass
    return code


if __name__ == "__main__":
    sys.exit(main())
