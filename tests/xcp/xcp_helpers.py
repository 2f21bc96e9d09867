"""A raw XCP master for the tests: command bytes in, response packets out (no pyxcp)."""
from __future__ import annotations

import struct

from tcu import calibration as tcal
from tcu.xcp import slave as xs
from tcu.xcp.image import CalImage
from tcu.xcp.seedkey import key_from_seed


def new_slave(cal=None, **kw) -> xs.XcpSlave:
    return xs.XcpSlave(CalImage(cal if cal is not None else tcal.load_calibration()), **kw)


class Raw:
    def __init__(self, slave: xs.XcpSlave):
        self.s = slave

    def cmd(self, *b: int) -> list[bytes]:
        return self.s.command(bytes(b))

    def one(self, *b: int) -> bytes:
        r = self.cmd(*b)
        assert len(r) == 1, r
        return r[0]

    def ok(self, *b: int) -> bytes:
        r = self.one(*b)
        assert r[0] == 0xFF, f"command {b[0]:#04x} refused: {r.hex()}"
        return r

    def err(self, *b: int) -> int:
        r = self.one(*b)
        assert r[0] == 0xFE, f"command {b[0]:#04x} accepted: {r.hex()}"
        return r[1]

    def connect(self) -> bytes:
        return self.ok(xs.CONNECT, 0)

    def unlock(self, resource: int = xs.RES_CALPAG) -> bytes:
        r = self.ok(xs.GET_SEED, 0, resource)
        seed = r[2:2 + r[1]]
        return self.ok(xs.UNLOCK, 4, *key_from_seed(resource, seed))

    def set_mta(self, address: int) -> None:
        self.ok(xs.SET_MTA, 0, 0, 0, *struct.pack("<I", address))

    def download(self, address: int, data: bytes) -> bytes:
        self.set_mta(address)
        return self.one(xs.DOWNLOAD, len(data), *data)

    def upload(self, address: int, n: int) -> bytes:
        self.set_mta(address)
        r = self.cmd(xs.UPLOAD, n)
        assert all(p[0] == 0xFF for p in r), r
        return b"".join(p[1:] for p in r)[:n]

    def daq(self, lists: list[list[list[tuple[int, int]]]], timestamps: bool = True) -> list[int]:
        """Configure dynamic DAQ: lists of ODTs of (address, size) entries; start them
        synchronously; the first PIDs."""
        self.ok(xs.FREE_DAQ)
        self.ok(xs.ALLOC_DAQ, 0, len(lists), 0)
        for i, odts in enumerate(lists):
            self.ok(xs.ALLOC_ODT, 0, i, 0, len(odts))
        for i, odts in enumerate(lists):
            for j, entries in enumerate(odts):
                self.ok(xs.ALLOC_ODT_ENTRY, 0, i, 0, j, len(entries))
        for i, odts in enumerate(lists):
            for j, entries in enumerate(odts):
                self.ok(xs.SET_DAQ_PTR, 0, i, 0, j, 0)
                for address, size in entries:
                    self.ok(xs.WRITE_DAQ, 0xFF, size, 0, *struct.pack("<I", address))
        pids = []
        for i in range(len(lists)):
            self.ok(xs.SET_DAQ_LIST_MODE, xs.MODE_TIMESTAMP if timestamps else 0, i, 0, 0, 0, 1, 0)
            pids.append(self.ok(xs.START_STOP_DAQ_LIST, 2, i, 0)[1])
        self.ok(xs.START_STOP_SYNCH, 1)
        return pids


def pack_odts(names, first_room: int = 3, room: int = 7):
    """First fit decreasing of measure variables into ODTs (as pyxcp does): a list of
    ODTs, each a list of Variables; the first ODT has ``first_room`` bytes (timestamp)."""
    from tcu.xcp import measure
    vs = sorted((measure.BY_NAME[n] for n in names), key=lambda v: -v.size)
    odts: list[list] = []
    free: list[int] = []
    for v in vs:
        for i, f in enumerate(free):
            if v.size <= f:
                odts[i].append(v)
                free[i] -= v.size
                break
        else:
            if not odts and v.size > first_room:
                odts.append([])
                free.append(first_room)
            odts.append([v])
            free.append((first_room if not odts[:-1] else room) - v.size)
    return odts


def decode_cycle(odts, packets: list[bytes], first_pid: int = 0, timestamps: bool = True):
    """One cycle's DAQ packets -> (timestamp [us], {name: value})."""
    by_pid = {p[0]: p for p in packets}
    out, ts = {}, None
    fmt = {"f32": "<f", "i32": "<i", "u8": "<B"}
    for j, odt in enumerate(odts):
        p = by_pid[first_pid + j]
        pos = 1
        if j == 0 and timestamps:
            ts = struct.unpack_from("<I", p, 1)[0]
            pos = 5
        for v in odt:
            out[v.name] = struct.unpack_from(fmt[v.dtype], p, pos)[0]
            pos += v.size
    return ts, out


def start_daq(raw: "Raw", odts) -> int:
    """Configure and start one DAQ list of ``odts`` (from pack_odts); its first PID."""
    lists = [[[(v.address, v.size) for v in odt] for odt in odts]]
    return raw.daq(lists)[0]
