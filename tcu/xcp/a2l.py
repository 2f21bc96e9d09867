"""The A2L file (ASAM MCD-2 MC 1.7) of the TCU's XCP slave, generated, never edited.

``python -m tcu.xcp a2l [--calibration FILE] [--out tcu.a2l]``. From the calibration
schema (``tcu.calibration.SCHEMA``: one CHARACTERISTIC per key, with the schema's limits,
its unit in a COMPU_METHOD, a value table for a bool or a choice) laid out as
``tcu.xcp.image`` does; from the TCU's measurable state (``tcu.xcp.measure``: one
MEASUREMENT per field of TcuInputs, TcuOutputs, TcuState, the enumerations with the
value tables of dbc/enums.py); MOD_PAR with the two memory segments and the two pages;
MOD_COMMON; and the XCP IF_DATA (protocol layer, DAQ, the 10 ms event, XCP on CAN with
the ids of dbc/xcp.py), preceded by its A2ML, the subset of ASAM's XCP 1.x A2ML these
blocks use, so a parser can read them.
"""
from __future__ import annotations

import re
from typing import Any

from dbc import xcp as xcp_ids

from . import measure, slave
from .image import CAL_BASE, CalImage, Param

MODULE = "aclamt_tcu"
DTYPE = {"f32": "FLOAT32_IEEE", "i32": "SLONG", "u8": "UBYTE"}
RECORD_LAYOUT = {"f32": "RL_F32", "i32": "RL_SLONG", "u8": "RL_UBYTE"}
F32_LIMIT = 3.4e38

_A2ML = """    /begin A2ML
      struct Protocol_Layer {
        uint; uint; uint; uint; uint; uint; uint; uint;
        uchar; uint;
        enum { "BYTE_ORDER_MSB_LAST" = 0, "BYTE_ORDER_MSB_FIRST" = 1 };
        enum { "ADDRESS_GRANULARITY_BYTE" = 1, "ADDRESS_GRANULARITY_WORD" = 2,
               "ADDRESS_GRANULARITY_DWORD" = 4 };
        taggedstruct {
          ("OPTIONAL_CMD" enum {
            "GET_COMM_MODE_INFO" = 0xFB, "GET_ID" = 0xFA, "GET_SEED" = 0xF8, "UNLOCK" = 0xF7,
            "SHORT_UPLOAD" = 0xF4, "SET_CAL_PAGE" = 0xEB, "GET_CAL_PAGE" = 0xEA,
            "GET_PAG_PROCESSOR_INFO" = 0xE9, "COPY_CAL_PAGE" = 0xE4, "GET_DAQ_CLOCK" = 0xDC,
            "GET_DAQ_PROCESSOR_INFO" = 0xDA, "GET_DAQ_RESOLUTION_INFO" = 0xD9,
            "GET_DAQ_EVENT_INFO" = 0xD7, "FREE_DAQ" = 0xD6, "ALLOC_DAQ" = 0xD5,
            "ALLOC_ODT" = 0xD4, "ALLOC_ODT_ENTRY" = 0xD3 })*;
          "COMMUNICATION_MODE_SUPPORTED" taggedunion {
            "BLOCK" taggedstruct { "SLAVE"; };
          };
        };
      };
      struct Daq_Event {
        char[101]; char[9]; uint;
        enum { "DAQ" = 1, "STIM" = 2, "DAQ_STIM" = 3 };
        uchar; uchar; uchar; uchar;
      };
      struct Timestamp_Supported {
        uint;
        enum { "NO_TIME_STAMP" = 0, "SIZE_BYTE" = 1, "SIZE_WORD" = 2, "SIZE_DWORD" = 4 };
        enum { "UNIT_1NS" = 0, "UNIT_10NS" = 1, "UNIT_100NS" = 2, "UNIT_1US" = 3,
               "UNIT_10US" = 4, "UNIT_100US" = 5, "UNIT_1MS" = 6, "UNIT_10MS" = 7,
               "UNIT_100MS" = 8, "UNIT_1S" = 9 };
        taggedstruct { "TIMESTAMP_FIXED"; };
      };
      struct Daq {
        enum { "STATIC" = 0, "DYNAMIC" = 1 };
        uint; uint; uchar;
        enum { "OPTIMISATION_TYPE_DEFAULT" = 0 };
        enum { "ADDRESS_EXTENSION_FREE" = 0, "ADDRESS_EXTENSION_ODT" = 1,
               "ADDRESS_EXTENSION_DAQ" = 3 };
        enum { "IDENTIFICATION_FIELD_TYPE_ABSOLUTE" = 0 };
        enum { "GRANULARITY_ODT_ENTRY_SIZE_DAQ_BYTE" = 1 };
        uchar;
        enum { "NO_OVERLOAD_INDICATION" = 0 };
        taggedstruct {
          block "TIMESTAMP_SUPPORTED" struct Timestamp_Supported;
          (block "EVENT" struct Daq_Event)*;
        };
      };
      struct Page {
        uchar;
        enum { "ECU_ACCESS_NOT_ALLOWED" = 0, "ECU_ACCESS_WITHOUT_XCP_ONLY" = 1,
               "ECU_ACCESS_WITH_XCP_ONLY" = 2, "ECU_ACCESS_DONT_CARE" = 3 };
        enum { "XCP_READ_ACCESS_NOT_ALLOWED" = 0, "XCP_READ_ACCESS_WITHOUT_ECU_ONLY" = 1,
               "XCP_READ_ACCESS_WITH_ECU_ONLY" = 2, "XCP_READ_ACCESS_DONT_CARE" = 3 };
        enum { "XCP_WRITE_ACCESS_NOT_ALLOWED" = 0, "XCP_WRITE_ACCESS_WITHOUT_ECU_ONLY" = 1,
               "XCP_WRITE_ACCESS_WITH_ECU_ONLY" = 2, "XCP_WRITE_ACCESS_DONT_CARE" = 3 };
      };
      struct Segment {
        uchar; uchar; uchar; uchar; uchar;
        taggedstruct {
          (block "PAGE" struct Page)*;
        };
      };
      struct CAN_Parameters {
        uint;
        taggedstruct {
          "CAN_ID_MASTER" ulong;
          "CAN_ID_SLAVE" ulong;
          "BAUDRATE" ulong;
        };
      };
      block "IF_DATA" taggedunion if_data {
        "XCP" struct {
          taggedstruct {
            block "PROTOCOL_LAYER" struct Protocol_Layer;
            block "SEGMENT" struct Segment;
            block "DAQ" struct Daq;
            block "XCP_ON_CAN" struct CAN_Parameters;
          };
        };
      };
    /end A2ML"""


def _s(text: str) -> str:
    """An A2L string: one line, quotes doubled, at most 255 characters."""
    text = " ".join(str(text).split()).replace('"', "'")
    return '"' + text[:255] + '"'


def _ident(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]", "_", text)


_UNIT_OVERRIDES = {"vehicle.gear_ratios": "-", "vehicle.final_ratio": "-",
                   "vehicle.J_e": "kg m^2", "vehicle.J_p": "kg m^2"}


def unit_of(p: Param) -> str:
    """The unit from the schema's text ("Nm, largest ACL request" -> "Nm")."""
    if p.key in _UNIT_OVERRIDES:
        return _UNIT_OVERRIDES[p.key]
    text = p.text.strip()
    if "," in text:
        head = text.split(",", 1)[0].strip()
        return head if len(head) <= 12 and ":" not in head else ""
    return text if " " not in text and len(text) <= 12 else ""


def _fmt(x: float) -> str:
    return repr(float(x)) if abs(x) < 1e16 else f"{x:.6e}"


def generate(cal: Any = None) -> str:
    """The A2L text for calibration ``cal`` (None: the shipped one)."""
    if cal is None:
        from tcu import calibration as tcal
        cal = tcal.load_calibration(None)
    image = CalImage(cal)
    from dbc import enums
    out: list[str] = []
    w = out.append
    w("ASAP2_VERSION 1 71")
    w(f'/begin PROJECT aclamt "ACL-AMT transmission controller on the aclamt bench"')
    w('  /begin HEADER "generated by python -m tcu.xcp a2l from tcu/calibration.py SCHEMA '
      'and tcu/xcp/measure.py; do not edit"')
    w('    VERSION "1"')
    w("  /end HEADER")
    w(f'  /begin MODULE {MODULE} "TCU: XCP on CAN slave (docs/xcp.md)"')
    w(_A2ML)
    cal_size, meas_size = image.size, measure.SIZE
    w('    /begin MOD_PAR "aclamt TCU"')
    w('      VERSION "1"')
    w('      NO_OF_INTERFACES 1')
    w(f'      /begin MEMORY_SEGMENT CAL "calibration: page 0 working (RAM), page 1 reference (FLASH)"')
    w(f"        DATA RAM INTERN 0x{CAL_BASE:08X} 0x{cal_size:X} -1 -1 -1 -1 -1")
    w("        /begin IF_DATA XCP")
    w("          /begin SEGMENT 0 2 0 0 0")
    w("            /begin PAGE 0 ECU_ACCESS_DONT_CARE XCP_READ_ACCESS_DONT_CARE XCP_WRITE_ACCESS_DONT_CARE /end PAGE")
    w("            /begin PAGE 1 ECU_ACCESS_DONT_CARE XCP_READ_ACCESS_DONT_CARE XCP_WRITE_ACCESS_NOT_ALLOWED /end PAGE")
    w("          /end SEGMENT")
    w("        /end IF_DATA")
    w("      /end MEMORY_SEGMENT")
    w(f'      /begin MEMORY_SEGMENT MEAS "measurement: TcuInputs, TcuOutputs, TcuState of the last cycle"')
    w(f"        VARIABLES RAM INTERN 0x{measure.MEAS_BASE:08X} 0x{meas_size:X} -1 -1 -1 -1 -1")
    w("      /end MEMORY_SEGMENT")
    w("    /end MOD_PAR")
    w('    /begin MOD_COMMON ""')
    w("      BYTE_ORDER MSB_LAST")
    w("      ALIGNMENT_BYTE 1")
    w("      ALIGNMENT_WORD 2")
    w("      ALIGNMENT_LONG 4")
    w("      ALIGNMENT_FLOAT32_IEEE 4")
    w("    /end MOD_COMMON")
    opt = ("GET_COMM_MODE_INFO GET_ID GET_SEED UNLOCK SHORT_UPLOAD SET_CAL_PAGE GET_CAL_PAGE "
           "GET_PAG_PROCESSOR_INFO COPY_CAL_PAGE GET_DAQ_CLOCK GET_DAQ_PROCESSOR_INFO "
           "GET_DAQ_RESOLUTION_INFO GET_DAQ_EVENT_INFO FREE_DAQ ALLOC_DAQ ALLOC_ODT ALLOC_ODT_ENTRY").split()
    w("    /begin IF_DATA XCP")
    w(f"      /begin PROTOCOL_LAYER 0x0100 1000 1000 0 0 0 0 0 {slave.MAX_CTO} {slave.MAX_DTO} "
      "BYTE_ORDER_MSB_LAST ADDRESS_GRANULARITY_BYTE")
    for c in opt:
        w(f"        OPTIONAL_CMD {c}")
    w("        COMMUNICATION_MODE_SUPPORTED BLOCK SLAVE")
    w("      /end PROTOCOL_LAYER")
    w(f"      /begin DAQ DYNAMIC {slave.MAX_DAQ} 1 0 OPTIMISATION_TYPE_DEFAULT ADDRESS_EXTENSION_FREE "
      f"IDENTIFICATION_FIELD_TYPE_ABSOLUTE GRANULARITY_ODT_ENTRY_SIZE_DAQ_BYTE {slave.MAX_ODT_ENTRY_SIZE} "
      "NO_OVERLOAD_INDICATION")
    w(f"        /begin TIMESTAMP_SUPPORTED {slave.TIMESTAMP_TICKS} SIZE_DWORD UNIT_1US TIMESTAMP_FIXED /end TIMESTAMP_SUPPORTED")
    w(f'        /begin EVENT "{slave.EVENT_NAME.decode()}" "{slave.EVENT_NAME.decode()}" 0 DAQ {slave.MAX_DAQ} '
      f"{slave.EVENT_CYCLE} {slave.EVENT_UNIT_1MS} 0 /end EVENT")
    w("      /end DAQ")
    w(f"      /begin XCP_ON_CAN 0x0100 CAN_ID_MASTER 0x{xcp_ids.CRO_ID:X} CAN_ID_SLAVE 0x{xcp_ids.DTO_ID:X} "
      f"BAUDRATE {xcp_ids.BITRATE} /end XCP_ON_CAN")
    w("    /end IF_DATA")
    for dt, rl in RECORD_LAYOUT.items():
        w(f"    /begin RECORD_LAYOUT {rl} FNC_VALUES 1 {DTYPE[dt]} ROW_DIR DIRECT /end RECORD_LAYOUT")

    # conversions: one IDENTICAL per unit, one value table per choice / bool / enum
    units: dict[str, str] = {}
    vtabs: dict[str, list[tuple[int, str]]] = {"bool": [(0, "false"), (1, "true")]}

    def cm_unit(unit: str) -> str:
        name = "CM_" + (_ident(unit) if unit else "1")
        units[name] = unit
        return name

    def cm_vtab(name: str, pairs: list[tuple[int, str]]) -> str:
        vtabs[name] = pairs
        return f"CM_{name}"

    chars = []
    for p in image.params:
        if p.dtype == "u8":
            if p.choices:
                cm = cm_vtab(_ident(p.key), list(enumerate(p.choices)))
                lo, hi = 0, len(p.choices) - 1
            else:
                cm, lo, hi = "CM_bool", 0, 1
        else:
            cm = cm_unit(unit_of(p))
            lo = p.lo if p.lo is not None else (-2**31 if p.dtype == "i32" else -F32_LIMIT)
            hi = p.hi if p.hi is not None else (2**31 - 1 if p.dtype == "i32" else F32_LIMIT)
        kind = "VAL_BLK" if p.count > 1 or p.kind.startswith("floats:") else "VALUE"
        body = [f"    /begin CHARACTERISTIC {p.key} {_s(p.text or p.key)}",
                f"      {kind} 0x{p.address:08X} {RECORD_LAYOUT[p.dtype]} 0 {cm} {_fmt(lo)} {_fmt(hi)}"]
        if kind == "VAL_BLK":
            body.append(f"      MATRIX_DIM {p.count}")
        body.append("    /end CHARACTERISTIC")
        chars.append("\n".join(body))
    meas = []
    for v in measure.VARIABLES:
        if v.enum:
            table = getattr(enums, v.enum)
            cm = cm_vtab(v.enum, [(int(e), e.name) for e in table])
        elif v.dtype == "u8" and v.field in ("acl_inhibit", "limp_soft", "kickdown", "exiting"):
            cm = "CM_bool"
        else:
            cm = cm_unit(v.unit)
        lo, hi = {"f32": (-F32_LIMIT, F32_LIMIT), "i32": (-2**31, 2**31 - 1), "u8": (0, 255)}[v.dtype]
        meas.append(f"    /begin MEASUREMENT {v.name} {_s(f'{v.group} {v.field}')} {DTYPE[v.dtype]} {cm} 0 0 "
                    f"{_fmt(lo)} {_fmt(hi)}\n      ECU_ADDRESS 0x{v.address:08X}\n    /end MEASUREMENT")
    for name, unit in sorted(units.items()):
        w(f'    /begin COMPU_METHOD {name} "" IDENTICAL "%.6" {_s(unit)} /end COMPU_METHOD')
    for name, pairs in sorted(vtabs.items()):
        w(f'    /begin COMPU_METHOD CM_{name} "" TAB_VERB "%.0" "" COMPU_TAB_REF VT_{name} /end COMPU_METHOD')
        w(f'    /begin COMPU_VTAB VT_{name} "" TAB_VERB {len(pairs)} '
          + " ".join(f"{k} {_s(t)}" for k, t in pairs) + " /end COMPU_VTAB")
    out.extend(chars)
    out.extend(meas)
    w("  /end MODULE")
    w("/end PROJECT")
    return "\n".join(out) + "\n"
