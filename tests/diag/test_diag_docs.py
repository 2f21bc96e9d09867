"""docs/diag.md carries the tables generated from the code; the README points to it."""
from pathlib import Path

from tcu.uds import doc

ROOT = Path(__file__).resolve().parents[2]


def test_the_tables_are_current():
    assert doc.generated() in doc.DOC.read_text(), "docs/diag.md is stale: run python -m tcu.uds.doc --write"


def test_the_readme_and_the_fault_doc_name_the_tester():
    readme = (ROOT / "README.md").read_text()
    assert "python -m tools.diag" in readme and "docs/diag.md" in readme
    assert "DTC" in (ROOT / "docs" / "faults.md").read_text()
