"""The UDS ids are in the contract: no DBC message may use them; the trace reader counts
them apart; the layers: tcu.core and dbc never import the diagnostic stack."""
import ast
from pathlib import Path

import cantools

from dbc import DBC_PATH, contract, diag

ROOT = Path(__file__).resolve().parents[2]


def test_a_dbc_frame_on_a_uds_id_is_refused():
    assert contract.problems(cantools.database.load_file(str(DBC_PATH))) == []
    text = Path(DBC_PATH).read_text(encoding="latin-1")
    extra = ('\nBO_ 2025 Intruder: 8 TCU\n SG_ Sig : 0|8@1+ (1,0) [0|255] "" PLANT\n')
    i = text.index("BO_ ")
    db = cantools.database.load_string(text[:i] + extra + text[i:], database_format="dbc", strict=False)
    found = contract.problems(db)
    assert found == ["Intruder frame id 0x7e9 is reserved for UDS TCU response (dbc/diag.py)"]


def test_the_ids():
    assert diag.DIAG_IDS == {0x7DF, 0x7E1, 0x7E9}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module.split(".")[0] if node.level == 0 else "." + node.module)
    return out


def test_layers():
    for f in ("tcu/core.py", "tcu/supervision.py", "tcu/schedule.py", "tcu/types.py", "tcu/nvm.py"):
        assert not _imports(ROOT / f) & {"can", "cantools", "isotp", "udsoncan", "hil"}, f
    for f in (ROOT / "tcu" / "uds").glob("*.py"):
        assert not _imports(f) & {"can", "cantools", "udsoncan", "hil", "tools"}, f.name
    assert not _imports(ROOT / "dbc" / "diag.py") - {"__future__", "typing"}


def test_the_trace_reader_counts_uds_frames_apart(tmp_path):
    from hil import trace
    p = tmp_path / "trace.log"
    p.write_text("(1.000000) hub0 7E1#0322F190CCCCCCCC\n(1.000100) hub0 7E9#1014" + "62F190414141\n")
    d = trace.decode_trace(p)
    assert d.diag == 2 and d.undecodable == 0
