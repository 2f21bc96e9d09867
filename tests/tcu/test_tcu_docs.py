"""docs/tcu.md carries the diagram and tables generated from the code."""
from tcu import diagram


def test_docs_carry_the_generated_diagram():
    text = diagram.DOC.read_text()
    assert diagram.generated() in text, "docs/tcu.md is stale: run python -m tcu.diagram --write"


def test_diagram_has_every_transition_and_fault():
    from tcu.core import TRANSITIONS
    from tcu.supervision import REACTION
    from tcu.types import FaultCode
    m = diagram.mermaid()
    assert m.count(" --> ") == len(TRANSITIONS) + 1
    assert set(REACTION) == {f for f in FaultCode if f != FaultCode.NONE}
