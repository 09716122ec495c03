"""A griffe extension for the API reference: reads torquemin's reST-flavoured docstrings
as Markdown.

torquemin's docstrings are numpy style with a few reST habits that Markdown would show
verbatim: cross-reference roles (``:class:`~torquemin.core.result.Result```), literal
blocks introduced by ``::`` and ``>>>`` doctest lines. This turns each role into inline
code (the last component for ``~``), ``text::`` into ``text:`` (the indented block after
it is already a Markdown code block) and a run of doctest lines into a ``pycon`` fence.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

ROLE = re.compile(r":(?:py:)?(?:class|func|data|mod|meth|attr|exc|obj|const):`(~?)([^`]+)`")
LITERAL_INTRO = re.compile(r"(?<=\S)::$", re.MULTILINE)


def _role(match: re.Match) -> str:
    tilde, target = match.groups()
    return f"`{target.rsplit('.', 1)[-1] if tilde else target}`"


def _doctests(text: str) -> str:
    out: list[str] = []
    block: list[str] = []
    indent = ""
    for line in text.splitlines() + [""]:
        stripped = line.strip()
        if stripped.startswith(">>>") or (block and stripped):
            if not block:
                indent = line[: len(line) - len(line.lstrip())]
            block.append(line[len(indent):] if line.startswith(indent) else stripped)
            continue
        if block:
            out += [f"{indent}```pycon", *[indent + b for b in block], f"{indent}```"]
            block = []
        out.append(line)
    return "\n".join(out[:-1])


def markdown_docstring(text: str) -> str:
    """The docstring ``text`` with its reST habits turned into Markdown."""
    text = ROLE.sub(_role, text)
    text = re.sub(r"``([^`]+)``", r"`\1`", text)
    text = LITERAL_INTRO.sub(":", text)
    return _doctests(text) if ">>>" in text else text


class MarkdownDocstrings(griffe.Extension):
    """Rewrites every docstring once it is loaded."""

    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if obj.docstring is not None:
            obj.docstring.value = markdown_docstring(obj.docstring.value)
