"""A minimal A2L reader for the tests: tokens (strings, numbers, words) and the
/begin ... /end tree. Enough to check what tcu.xcp.a2l writes without pya2ldb."""
from __future__ import annotations

import re
from dataclasses import dataclass, field

_TOKEN = re.compile(r'"(?:[^"\\]|\\.|"")*"|/\*.*?\*/|//[^\n]*|/begin|/end|[^\s"]+', re.S)


@dataclass
class Block:
    kind: str
    args: list[str] = field(default_factory=list)
    children: list["Block"] = field(default_factory=list)

    def all(self, kind: str) -> list["Block"]:
        out = []
        for c in self.children:
            if c.kind == kind:
                out.append(c)
            out.extend(c.all(kind))
        return out


def tokens(text: str) -> list[str]:
    return [t for t in _TOKEN.findall(text) if not t.startswith(("/*", "//"))]


def parse(text: str) -> Block:
    root = Block("ROOT")
    stack = [root]
    toks = tokens(text)
    i = 0
    while i < len(toks):
        t = toks[i]
        if t == "/begin":
            b = Block(toks[i + 1])
            stack[-1].children.append(b)
            stack.append(b)
            i += 2
            continue
        if t == "/end":
            if stack[-1].kind != toks[i + 1]:
                raise ValueError(f"/end {toks[i + 1]} closes /begin {stack[-1].kind}")
            stack.pop()
            i += 2
            continue
        stack[-1].args.append(t[1:-1] if t.startswith('"') else t)
        i += 1
    if len(stack) != 1:
        raise ValueError(f"unclosed /begin {stack[-1].kind}")
    return root


def number(t: str) -> float:
    return int(t, 16) if t.lower().startswith("0x") else float(t)
