"""Run docker-compose.yml with plain podman commands (``up``, ``down``, ``print``).

Debian 12's podman 4.3 and podman-compose 1.0.3 honour neither ``depends_on`` conditions nor
``--scale``, and podman's health checks need systemd timers, which a CI container does not
have. This translates the compose file into the equivalent ``podman volume/network create``
and ``podman run`` commands itself, for exactly the keys the file uses; any other key is an
error (so the file cannot grow a setting that this silently drops), and a health check that
gates ``service_healthy`` is polled here with ``podman healthcheck run``.

    python3 scripts/compose_podman.py up --project P --build-image IMG [--scale worker=2]
    python3 scripts/compose_podman.py down --project P
    python3 scripts/compose_podman.py print --project P --build-image IMG   # the commands only

Names follow Compose: ``P_VOLUME``, ``P_NETWORK``, containers ``P_SERVICE_N``; every object
carries the label ``io.shadowgt.compose.project=P`` and ``down`` removes everything with it.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import yaml

LABEL = "io.shadowgt.compose.project"
SERVICE_LABEL = "io.shadowgt.compose.service"
TOP_LEVEL_KEYS = {"name", "services", "volumes", "networks"}
SERVICE_KEYS = {
    "image", "build", "command", "environment", "ports", "volumes", "networks", "depends_on",
    "healthcheck", "restart", "shm_size", "read_only", "tmpfs", "security_opt", "cap_drop",
    "cap_add", "user",
}
HEALTHCHECK_KEYS = {"test", "interval", "timeout", "retries", "start_period", "disable"}
NETWORK_KEYS = {"internal", "driver"}
HEALTHY_TIMEOUT_S = 120.0
"""Longest wait for a ``service_healthy`` dependency."""
HEALTH_POLL_S = 0.5

_VAR = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?::-([^}]*))?\}")


class ComposeError(ValueError):
    """The compose file uses something this translation does not support."""


def interpolate(text: str, env: dict[str, str]) -> str:
    """Compose's ``${VAR}`` and ``${VAR:-default}`` (an empty or unset VAR takes the default)."""

    def sub(m: re.Match) -> str:
        value = env.get(m.group(1))
        if value:
            return value
        if m.group(2) is not None:
            return m.group(2)
        if value is None:
            raise ComposeError(f"${{{m.group(1)}}} is not set and has no default")
        return value

    return _VAR.sub(sub, text)


def load(path: Path, env: dict[str, str] | None = None) -> dict:
    """The compose file, interpolated, with every key checked against what is supported."""
    data = yaml.safe_load(interpolate(path.read_text(encoding="utf-8"), dict(os.environ if env is None else env)))
    unknown = set(data) - TOP_LEVEL_KEYS
    if unknown:
        raise ComposeError(f"unsupported top-level keys: {sorted(unknown)}")
    for name, svc in data["services"].items():
        unknown = set(svc) - SERVICE_KEYS
        if unknown:
            raise ComposeError(f"service {name}: unsupported keys: {sorted(unknown)}")
        if set(svc.get("healthcheck") or {}) - HEALTHCHECK_KEYS:
            raise ComposeError(f"service {name}: unsupported healthcheck keys")
        if ("image" in svc) == ("build" in svc):
            raise ComposeError(f"service {name}: give exactly one of image and build")
        build = svc.get("build")
        if build is not None and build not in (".", "./"):
            raise ComposeError(f"service {name}: only `build: .` is supported")
        for dep in depends_on(svc):
            if dep not in data["services"]:
                raise ComposeError(f"service {name} depends on unknown service {dep}")
        for net in svc.get("networks") or []:
            if net not in (data.get("networks") or {}):
                raise ComposeError(f"service {name}: network {net} is not declared")
    for net, spec in (data.get("networks") or {}).items():
        if set(spec or {}) - NETWORK_KEYS or (spec or {}).get("driver", "bridge") != "bridge":
            raise ComposeError(f"network {net}: only bridge networks with `internal` are supported")
    return data


def depends_on(svc: dict) -> dict[str, str]:
    """Service -> condition (``service_started`` for the list form)."""
    dep = svc.get("depends_on") or {}
    if isinstance(dep, list):
        return {d: "service_started" for d in dep}
    return {d: (spec or {}).get("condition", "service_started") for d, spec in dep.items()}


def start_order(services: dict) -> list[str]:
    """Services with every dependency before its dependents (Compose's order)."""
    order: list[str] = []
    visiting: set[str] = set()

    def visit(name: str) -> None:
        if name in order:
            return
        if name in visiting:
            raise ComposeError(f"depends_on cycle through {name}")
        visiting.add(name)
        for dep in depends_on(services[name]):
            visit(dep)
        visiting.discard(name)
        order.append(name)

    for name in services:
        visit(name)
    return order


def service_networks(data: dict, svc: dict) -> list[str]:
    return list(svc.get("networks") or ["default"])


def health_args(hc: dict | None) -> list[str]:
    """podman's health-check options for a compose ``healthcheck``."""
    if not hc:
        return []
    if hc.get("disable"):
        return ["--no-healthcheck"]
    test = hc.get("test")
    args: list[str] = []
    if isinstance(test, str):
        args += ["--health-cmd", test]  # podman runs a plain string with /bin/sh -c, as Compose does
    elif isinstance(test, list) and test:
        kind, rest = test[0], [str(t) for t in test[1:]]
        if kind == "NONE":
            return ["--no-healthcheck"]
        if kind == "CMD":
            args += ["--health-cmd", json.dumps(rest)]
        elif kind == "CMD-SHELL" and len(rest) == 1:
            args += ["--health-cmd", rest[0]]
        else:
            raise ComposeError(f"unsupported healthcheck test {test!r}")
    for key, opt in (("interval", "--health-interval"), ("timeout", "--health-timeout"),
                     ("retries", "--health-retries"), ("start_period", "--health-start-period")):
        if key in hc:
            args += [opt, str(hc[key])]
    return args


def volume_arg(project: str, declared: dict, entry) -> list[str]:
    if isinstance(entry, dict):
        raise ComposeError("only the short volume syntax (SOURCE:TARGET[:ro]) is supported")
    parts = str(entry).split(":")
    if len(parts) == 1:
        return ["--volume", parts[0]]  # anonymous volume
    src = parts[0]
    if src in declared:
        src = f"{project}_{src}"
    elif not src.startswith(("/", ".")):
        raise ComposeError(f"volume {src} is not declared")
    else:
        src = str(Path(src).resolve())
    return ["--volume", ":".join([src, *parts[1:]])]


def run_args(data: dict, project: str, name: str, index: int, build_image: str | None) -> list[str]:
    """``podman run`` argv (``podman`` first) for replica ``index`` (from 1) of service ``name``."""
    svc = data["services"][name]
    declared = data.get("volumes") or {}
    args = ["podman", "run", "--detach", "--pull", "never",
            "--name", f"{project}_{name}_{index}",
            "--label", f"{LABEL}={project}", "--label", f"{SERVICE_LABEL}={name}"]
    for net in service_networks(data, svc):
        # The service's name resolves on each of its networks (aardvark-dns), as in Compose.
        args += ["--network", f"{project}_{net}:alias={name}"]
    env = svc.get("environment") or {}
    if isinstance(env, list):
        env = dict(item.split("=", 1) if "=" in item else (item, os.environ.get(item, "")) for item in env)
    for k, v in env.items():
        args += ["--env", f"{k}={'' if v is None else v}"]
    for v in svc.get("volumes") or []:
        args += volume_arg(project, declared, v)
    for p in svc.get("ports") or []:
        args += ["--publish", str(p)]
    if svc.get("restart"):
        args += ["--restart", str(svc["restart"])]
    if svc.get("shm_size"):
        args += ["--shm-size", str(svc["shm_size"])]
    if svc.get("read_only"):
        args += ["--read-only"]
    tmpfs = svc.get("tmpfs") or []
    for t in [tmpfs] if isinstance(tmpfs, str) else tmpfs:
        args += ["--tmpfs", str(t)]
    for s in svc.get("security_opt") or []:
        args += ["--security-opt", str(s)]
    for c in svc.get("cap_drop") or []:
        args += ["--cap-drop", str(c)]
    for c in svc.get("cap_add") or []:
        args += ["--cap-add", str(c)]
    if svc.get("user"):
        args += ["--user", str(svc["user"])]
    args += health_args(svc.get("healthcheck"))
    if "build" in svc:
        if not build_image:
            raise ComposeError(f"service {name} is built: give --build-image")
        args.append(build_image)
    else:
        args.append(str(svc["image"]))
    cmd = svc.get("command")
    if cmd is not None:
        args += shlex.split(cmd) if isinstance(cmd, str) else [str(c) for c in cmd]
    return args


def up_commands(data: dict, project: str, build_image: str | None, scale: dict[str, int]) -> list[list[str]]:
    """Every command ``up`` runs, in order (health waits excluded)."""
    label = ["--label", f"{LABEL}={project}"]
    cmds = []
    for vol in data.get("volumes") or {}:
        cmds.append(["podman", "volume", "create", *label, f"{project}_{vol}"])
    nets = dict(data.get("networks") or {})
    if any(not svc.get("networks") for svc in data["services"].values()):
        nets.setdefault("default", {})
    for net, spec in nets.items():
        cmds.append(["podman", "network", "create", *label,
                     *(["--internal"] if (spec or {}).get("internal") else []), f"{project}_{net}"])
    for name in start_order(data["services"]):
        for i in range(1, scale.get(name, 1) + 1):
            cmds.append(run_args(data, project, name, i, build_image))
    return cmds


def podman(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["podman", *args], check=check, capture_output=True, text=True)


def wait_healthy(container: str, timeout_s: float = HEALTHY_TIMEOUT_S) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        r = podman("healthcheck", "run", container, check=False)
        if r.returncode == 0:
            return
        state = podman("inspect", "--format", "{{.State.Status}}", container, check=False).stdout.strip()
        if state not in ("running", "created", "configured"):
            raise SystemExit(f"compose_podman: {container} is {state or 'gone'} before it became healthy")
        if time.monotonic() > deadline:
            raise SystemExit(f"compose_podman: {container} not healthy after {timeout_s:.0f} s: {r.stdout}{r.stderr}")
        time.sleep(HEALTH_POLL_S)


def up(data: dict, project: str, build_image: str | None, scale: dict[str, int]) -> None:
    started: dict[str, list[str]] = {}
    for cmd in up_commands(data, project, build_image, scale):
        if cmd[1] == "run":
            name = next(a.split("=", 1)[1] for a in cmd if a.startswith(f"{SERVICE_LABEL}="))
            for dep, cond in depends_on(data["services"][name]).items():
                if cond == "service_healthy":
                    for c in started[dep]:
                        wait_healthy(c)
                elif cond != "service_started":
                    raise ComposeError(f"unsupported depends_on condition {cond}")
            started.setdefault(name, []).append(cmd[cmd.index("--name") + 1])
        print("+", " ".join(cmd), file=sys.stderr)
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            raise SystemExit(f"compose_podman: {' '.join(cmd[:3])} failed: {r.stderr.strip()}")


def down(project: str) -> None:
    """Remove every container, network and volume labelled with ``project`` (errors ignored)."""
    flt = f"label={LABEL}={project}"
    ids = podman("ps", "--all", "--quiet", "--filter", flt, check=False).stdout.split()
    if ids:
        podman("rm", "--force", "--time", "2", *ids, check=False)
    nets = podman("network", "ls", "--quiet", "--filter", flt, check=False).stdout.split()
    if nets:
        podman("network", "rm", "--force", *nets, check=False)
    vols = podman("volume", "ls", "--quiet", "--filter", flt, check=False).stdout.split()
    if vols:
        podman("volume", "rm", "--force", *vols, check=False)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("action", choices=["up", "down", "print"])
    p.add_argument("--file", default=str(Path(__file__).resolve().parent.parent / "docker-compose.yml"))
    p.add_argument("--project", required=True)
    p.add_argument("--build-image", help="the image built from the Dockerfile, for services with `build`")
    p.add_argument("--scale", action="append", default=[], metavar="SERVICE=N")
    a = p.parse_args(argv)
    if a.action == "down":
        down(a.project)
        return 0
    data = load(Path(a.file))
    scale = {}
    for s in a.scale:
        name, _, n = s.partition("=")
        if name not in data["services"] or not n.isdigit():
            p.error(f"--scale {s}: give SERVICE=N for a service of the file")
        scale[name] = int(n)
    if a.action == "print":
        for cmd in up_commands(data, a.project, a.build_image, scale):
            print(" ".join(cmd))
        return 0
    up(data, a.project, a.build_image, scale)
    return 0


if __name__ == "__main__":
    sys.exit(main())
