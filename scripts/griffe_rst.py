"""A griffe extension for the guide (``mkdocs.yml``): shadowgt's numpydoc docstrings read as Markdown.

The docstrings are written for ``help()`` and numpydoc, with a few reStructuredText
habits that mkdocstrings would print as they are: roles (``:func:`render```), double
backquotes, ``::`` before a literal block, and numbered references (``[1]_``, ``.. [1]``).
This rewrites each docstring's text as it is loaded, before mkdocstrings parses its
sections; the source stays as it is.

Roles become code, not links: a link to an object no page shows would fail the strict build.
"""

from __future__ import annotations

import re

import griffe

ROLE = re.compile(r":(?:py:)?(?:func|class|data|attr|meth|mod|obj|exc|const):`(~?)([^`]+)`")
REFERENCE_USE = re.compile(r"\[(\d+)\]_")
REFERENCE_DEF = re.compile(r"^(\s*)\.\. \[(\d+)\]", re.M)


def _role(m: re.Match) -> str:
    target = m.group(2).strip()
    if m.group(1):  # "~a.b.c" shows "c"
        target = target.rsplit(".", 1)[-1]
    return f"`{target}`"


def markdown(text: str) -> str:
    """The docstring ``text`` with its reStructuredText habits made Markdown."""
    text = ROLE.sub(_role, text)
    text = re.sub(r"``([^`]+?)``", r"`\1`", text)
    text = REFERENCE_USE.sub(r"[\1]", text)
    text = REFERENCE_DEF.sub(r"\n\1[\2]", text)  # each reference a paragraph of its own
    # "Text::" then an indented block: Markdown already reads the block as code; keep one colon.
    text = re.sub(r"(\S)::[ \t]*$", r"\1:", text, flags=re.M)
    text = re.sub(r"^[ \t]*::[ \t]*$", "", text, flags=re.M)
    return text


class RstDocstrings(griffe.Extension):
    def on_object(self, *, obj: griffe.Object, loader: griffe.GriffeLoader, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = markdown(obj.docstring.value)

    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs) -> None:
        # The top-level package is not among the objects on_object sees.
        if pkg.docstring is not None:
            pkg.docstring.value = markdown(pkg.docstring.value)
