"""POV-Ray scene-language templates with numeric slots only.

Each ``*.pov`` file here is a :class:`string.Template`; ``worker.scene`` fills
its ``${slots}`` with numbers (or with text it assembled from other filled
templates), never with text from a request: the scene language can read and
write files, so request strings must not reach it.
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from string import Template


@lru_cache(maxsize=None)
def load(name: str) -> Template:
    """The template ``name`` (e.g. ``"cylinder"``) from this package."""
    if not name.isidentifier():
        raise ValueError(f"bad template name {name!r}")
    return Template(resources.files(__name__).joinpath(f"{name}.pov").read_text(encoding="utf-8"))
