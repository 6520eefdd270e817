"""Processes on this machine by ancestry (other engineers' tests run POV-Ray here too)."""

from __future__ import annotations

import os
from pathlib import Path


def _ppids() -> dict[int, int]:
    out = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                for line in (d / "status").read_text().splitlines():
                    if line.startswith("PPid:"):
                        out[int(d.name)] = int(line.split()[1])
                        break
            except OSError:
                continue
    return out


def descendants(pid: int) -> set[int]:
    """Every live process below ``pid``."""
    ppid = _ppids()
    kids: dict[int, list[int]] = {}
    for p, pp in ppid.items():
        kids.setdefault(pp, []).append(p)
    out, todo = set(), [pid]
    while todo:
        for k in kids.get(todo.pop(), []):
            if k not in out:
                out.add(k)
                todo.append(k)
    return out


def cmdline(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode("utf-8", "replace").split("\0")[:-1]
    except OSError:
        return []


def exe_name(pid: int) -> str:
    try:
        return os.path.basename(os.readlink(f"/proc/{pid}/exe"))
    except OSError:
        return ""


def povray_below(pid: int) -> list[int]:
    """POV-Ray processes (the binary, not bubblewrap around it) below ``pid``."""
    return [p for p in descendants(pid) if exe_name(p).startswith("povray")]


def with_argument(arg: str) -> list[int]:
    """Every process on the machine whose command line holds ``arg`` exactly."""
    return [int(d.name) for d in Path("/proc").iterdir() if d.name.isdigit() and arg in cmdline(int(d.name))]
