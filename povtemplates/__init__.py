"""POV-Ray scene-language templates with numeric slots only.

Each ``*.pov`` file here is a :class:`string.Template`; ``shadowgt.scene`` fills
its ``${slots}`` with numbers (or with text it assembled from other filled
templates), never with text from a request: the scene language can read and
write files, so request strings must not reach it.
"""

from __future__ import annotations

import re
from functools import lru_cache
from importlib import resources
from string import Template

_WORD = re.compile(r"#?[A-Za-z_][A-Za-z0-9_]*")
# POV-Ray ends a ``//`` comment at CR as well as at LF: so must the filter, or
# ``// x\r#fopen ...`` would read as one comment here and as a directive there.
_COMMENT = re.compile(r"//[^\r\n]*|/\*.*?\*/", re.S)
_ALLOWED_CHARS = re.compile(r"[^\n\x20-\x7e]")
"""The templates are printable ASCII and LF; anything else (CR, NUL, form feed, other
control characters, non-ASCII) is refused rather than second-guessing POV-Ray's tokenizer."""
_NUMBER = re.compile(r"(?<![A-Za-z_])\d*\.?\d+(?:[eE][+-]?\d+)?")
_SLOT = re.compile(r"\$\{[A-Za-z_][A-Za-z0-9_]*\}")
_TEMPLATE_FILE_LITERAL = re.compile(r'\bpng "tex\$\{index\}\.png"')
"""The one string literal a template has: ``texture.pov``'s image file, named by its index slot."""
_FILE_LITERAL = re.compile(r'\bpng "([^"\n]*)"')


def _words(text: str) -> set[str]:
    text = _COMMENT.sub(" ", text)
    text = _SLOT.sub(" ", text)
    text = _NUMBER.sub(" ", text)
    return set(_WORD.findall(text))


@lru_cache(maxsize=None)
def load(name: str) -> Template:
    """The template ``name`` (e.g. ``"cylinder"``) from this package."""
    if not name.isidentifier():
        raise ValueError(f"bad template name {name!r}")
    return Template(resources.files(__name__).joinpath(f"{name}.pov").read_text(encoding="utf-8"))


@lru_cache(maxsize=1)
def vocabulary() -> frozenset[str]:
    """Every word (keyword, directive, identifier) the templates themselves use."""
    words: set[str] = set()
    for entry in resources.files(__name__).iterdir():
        if entry.name.endswith(".pov"):
            words |= _words(_TEMPLATE_FILE_LITERAL.sub(" png ", entry.read_text(encoding="utf-8")))
    return frozenset(words)


def foreign_words(scene_text: str, allowed_files: frozenset[str] = frozenset()) -> list[str]:
    """Words of ``scene_text`` that no template uses, and any string literal but ``png "NAME"`` with
    NAME one of ``allowed_files`` (the texture files the runner writes, named by shadowgt, never by a request).

    POV-Ray 3.7 does not apply its I/O restrictions to ``#fopen``, so this is
    the check that keeps scene text to the templates' vocabulary: without
    string literals and file directives, the scene language cannot name a file
    (but the images it is given to read).
    """
    if allowed_files:
        # Only an image_map's file after the png keyword, only a name given; every other quote stays.
        scene_text = _FILE_LITERAL.sub(lambda m: " png " if m.group(1) in allowed_files else m.group(0), scene_text)
    bad = sorted(_words(scene_text) - vocabulary())
    if '"' in _COMMENT.sub(" ", scene_text):
        bad.append('"')
    odd = sorted(set(_ALLOWED_CHARS.findall(scene_text)))
    bad += [f"U+{ord(c):04X}" for c in odd[:10]]
    return bad
