"""A tiny s-expression reader that keeps line numbers, for located PDDL error messages."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Atom:
    text: str
    line: int


@dataclass
class SList:
    items: list
    line: int

    def head(self) -> str:
        return self.items[0].text.lower() if self.items and isinstance(self.items[0], Atom) else ""


def parse(text: str) -> list:
    """All top-level expressions of ``text`` (comments after ``;`` dropped)."""
    stack: list[SList] = [SList([], 1)]
    for lineno, line in enumerate(text.splitlines(), 1):
        code = line.split(";", 1)[0]
        i, n = 0, len(code)
        while i < n:
            ch = code[i]
            if ch.isspace():
                i += 1
            elif ch == "(":
                node = SList([], lineno)
                stack[-1].items.append(node)
                stack.append(node)
                i += 1
            elif ch == ")":
                if len(stack) > 1:
                    stack.pop()
                i += 1
            else:
                j = i
                while j < n and not code[j].isspace() and code[j] not in "()":
                    j += 1
                stack[-1].items.append(Atom(code[i:j], lineno))
                i = j
    return stack[0].items


def section(define: SList, key: str) -> SList | None:
    """The ``(:key ...)`` child of a ``(define ...)`` form."""
    for item in define.items:
        if isinstance(item, SList) and item.head() == key:
            return item
    return None
