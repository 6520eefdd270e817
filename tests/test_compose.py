"""The container files agree with the code: docker-compose.yml and the Dockerfile are only parsed
here (no Docker engine needed), and every command and variable in them is checked against the real
CLI parser and :class:`shadowgt.settings.Settings`."""

from __future__ import annotations

import contextlib
import io
import json
import shlex
from pathlib import Path
from urllib.parse import urlparse

import pytest
import yaml

from shadowgt.cli import build_parser
from shadowgt.settings import Settings

ROOT = Path(__file__).resolve().parent.parent
COMPOSE = ROOT / "docker-compose.yml"
DOCKERFILE = ROOT / "Dockerfile"
APP_SERVICES = ("api", "worker")


# --- helpers ----------------------------------------------------------------


def cli_error(cmd: list[str]) -> str | None:
    """None when the real ``shadowgt`` parser accepts ``cmd`` (a full argv, ``shadowgt`` first),
    else what it printed."""
    if not cmd or cmd[0] != "shadowgt":
        return f"not a shadowgt command: {cmd!r}"
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            build_parser().parse_args(cmd[1:])
    except SystemExit as e:
        return err.getvalue().strip() or f"exit status {e.code}"
    return None


def subcommand(cmd: list[str]) -> str:
    return build_parser().parse_args(cmd[1:]).command


def as_argv(command) -> list[str]:
    """A compose ``command`` (string or list) as an argv list."""
    return shlex.split(command) if isinstance(command, str) else [str(c) for c in command]


def environment(service: dict) -> dict[str, str]:
    env = service.get("environment") or {}
    if isinstance(env, list):
        env = dict(item.split("=", 1) if "=" in item else (item, "") for item in env)
    return {str(k): "" if v is None else str(v) for k, v in env.items()}


def mounts(service: dict) -> list[tuple[str, str]]:
    """(source, target) of every volume entry, short or long syntax."""
    out = []
    for v in service.get("volumes") or []:
        if isinstance(v, str):
            parts = v.split(":")
            out.append((parts[0], parts[1]) if len(parts) > 1 else ("", parts[0]))
        else:
            out.append((str(v.get("source", "")), str(v["target"])))
    return out


def named_mounts(service: dict, declared: dict) -> dict[str, str]:
    """Named volume -> mount point (bind mounts and anonymous volumes left out)."""
    return {src: dst for src, dst in mounts(service) if src in declared}


def depends_on(service: dict) -> dict[str, dict]:
    dep = service.get("depends_on") or {}
    if isinstance(dep, list):
        return {name: {"condition": "service_started"} for name in dep}
    return dep


def setting_aliases() -> set[str]:
    return {f.alias for f in Settings.model_fields.values() if f.alias}


def dockerfile_instructions(text: str) -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) with line continuations joined and comments dropped."""
    out, buf = [], ""
    for raw in text.splitlines():
        line = raw.strip()
        if not buf and (not line or line.startswith("#")):
            continue
        if buf and line.startswith("#"):
            continue
        if line.endswith("\\"):
            buf += line[:-1] + " "
            continue
        buf += line
        word, _, rest = buf.strip().partition(" ")
        out.append((word.upper(), rest.strip()))
        buf = ""
    return out


def dockerfile_env(args: str) -> dict[str, str]:
    parts = shlex.split(args)
    if parts and "=" not in parts[0]:  # legacy form: ENV KEY value with spaces
        return {parts[0]: " ".join(parts[1:])}
    return dict(p.split("=", 1) for p in parts)


def exec_form(args: str) -> list[str]:
    args = args.strip()
    return json.loads(args) if args.startswith("[") else shlex.split(args)


# --- fixtures ---------------------------------------------------------------


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load(COMPOSE.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def services(compose) -> dict:
    return compose["services"]


@pytest.fixture(scope="module")
def dockerfile() -> list[tuple[str, str]]:
    return dockerfile_instructions(DOCKERFILE.read_text(encoding="utf-8"))


# --- (a) commands ------------------------------------------------------------


def test_the_helper_rejects_bad_commands():
    assert cli_error(["shadowgt", "worker"]) is None
    assert cli_error(["shadowgt", "api", "--host", "0.0.0.0", "--port", "8000"]) is None
    assert cli_error(["shadowgt", "wrker"]) is not None
    assert "invalid choice" in cli_error(["shadowgt", "wrker"])
    assert cli_error(["shadowgt", "api", "--prot", "8000"]) is not None
    assert cli_error(["shadowgt", "api", "--port", "eighty"]) is not None
    assert cli_error(["shadowgt", "worker", "--workers", "4"]) is not None
    assert cli_error(["python", "-m", "shadowgt.cli", "worker"]) is not None


def test_expected_services(services):
    assert {"redis", "api", "worker"} <= set(services)
    for name in APP_SERVICES:
        build = services[name].get("build")
        context = build if isinstance(build, str) else (build or {}).get("context")
        assert context in (".", "./"), f"{name} should build the repository's Dockerfile"


def test_every_shadowgt_command_parses(services):
    checked = 0
    for name, svc in services.items():
        if "command" not in svc:
            continue
        cmd = as_argv(svc["command"])
        if cmd and cmd[0] == "shadowgt":
            assert cli_error(cmd) is None, f"{name}: {cmd!r}: {cli_error(cmd)}"
            checked += 1
    assert checked >= 2


@pytest.mark.parametrize("name", APP_SERVICES)
def test_service_runs_its_subcommand(services, name):
    cmd = as_argv(services[name]["command"])
    assert cli_error(cmd) is None, cli_error(cmd)
    assert subcommand(cmd) == name


def test_api_listens_on_the_published_port(services):
    args = build_parser().parse_args(as_argv(services["api"]["command"])[1:])
    assert args.host == "0.0.0.0", "the API must listen on all interfaces inside its container"
    container_ports = {str(p).rsplit(":", 1)[-1].split("/")[0] for p in services["api"].get("ports", [])}
    assert str(args.port) in container_ports


# --- (b) environment -----------------------------------------------------------


@pytest.mark.parametrize("name", APP_SERVICES)
def test_environment_is_read_by_the_code(services, name):
    env = environment(services[name])
    unknown = set(env) - setting_aliases()
    assert not unknown, f"{name} sets variables no Settings field reads: {sorted(unknown)}"


@pytest.mark.parametrize("name", APP_SERVICES)
def test_environment_values_validate(services, name, monkeypatch):
    for alias in setting_aliases():
        monkeypatch.delenv(alias, raising=False)
    env = environment(services[name])
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    s = Settings()
    assert s.redis_url == env["REDIS_URL"]
    assert str(s.data_dir) == env["SHADOWGT_DATA_DIR"]


# --- (c) redis and the shared data volume -------------------------------------


@pytest.mark.parametrize("name", APP_SERVICES)
def test_redis_url_points_at_the_redis_service(services, name):
    url = urlparse(environment(services[name])["REDIS_URL"])
    assert url.scheme == "redis"
    assert url.hostname == "redis" and "redis" in services
    assert (url.port or 6379) == 6379


def test_api_and_worker_share_the_data_volume(compose, services):
    declared = compose.get("volumes") or {}
    assert {"redis-data", "shadowgt-data"} <= set(declared)
    per_service = {}
    for name in APP_SERVICES:
        data_dir = environment(services[name])["SHADOWGT_DATA_DIR"]
        named = named_mounts(services[name], declared)
        at_data_dir = [src for src, dst in named.items() if dst == data_dir]
        assert at_data_dir, f"{name}: no named volume mounted at SHADOWGT_DATA_DIR={data_dir}"
        per_service[name] = (at_data_dir[0], data_dir)
    assert per_service["api"] == per_service["worker"]
    assert per_service["api"][0] == "shadowgt-data"


# --- (d) redis persistence and start order ---------------------------------------


def test_redis_is_persistent_and_healthchecked(compose, services):
    redis = services["redis"]
    cmd = as_argv(redis["command"])
    assert cmd[0] == "redis-server"
    assert "--appendonly" in cmd and cmd[cmd.index("--appendonly") + 1] == "yes"
    assert dict(mounts(redis)).get("redis-data") == "/data"
    test = redis["healthcheck"]["test"]
    test = " ".join(test) if isinstance(test, list) else test
    assert "redis-cli" in test and "ping" in test
    assert not redis["healthcheck"].get("disable")


@pytest.mark.parametrize("name", APP_SERVICES)
def test_waits_for_a_healthy_redis(services, name):
    assert depends_on(services[name]).get("redis", {}).get("condition") == "service_healthy"


# --- (e) workers scale ------------------------------------------------------------


def test_worker_is_scalable(services):
    worker = services["worker"]
    assert "container_name" not in worker
    assert not worker.get("ports")
    assert "hostname" not in worker


# --- (f) the Dockerfile ---------------------------------------------------------------


def test_dockerfile_base_and_povray(dockerfile):
    assert dockerfile[0] == ("FROM", "python:3.11-slim-bookworm")
    runs = [args for word, args in dockerfile if word == "RUN"]
    assert any("apt-get install" in r and "povray" in shlex.split(r.replace("&&", " ")) for r in runs)
    assert any(r.startswith("pip install .") or "pip install . " in r or r.endswith("pip install .") for r in runs)
    assert not any("[test]" in r for r in runs), "the image installs no test extras"


def test_dockerfile_cmd_parses(dockerfile):
    cmds = [args for word, args in dockerfile if word == "CMD"]
    assert cmds, "no CMD"
    cmd = exec_form(cmds[-1])
    assert cli_error(cmd) is None, cli_error(cmd)
    assert subcommand(cmd) == "api"
    exposed = {a for word, args in dockerfile if word == "EXPOSE" for a in args.split()}
    assert str(build_parser().parse_args(cmd[1:]).port) in exposed


def test_dockerfile_data_dir_is_the_volume(dockerfile):
    env = {}
    for word, args in dockerfile:
        if word == "ENV":
            env.update(dockerfile_env(args))
    volumes = [v for word, args in dockerfile if word == "VOLUME" for v in exec_form(args)]
    assert env.get("SHADOWGT_DATA_DIR") in volumes
    ours = {k for k in env if k.startswith("SHADOWGT_") or k == "REDIS_URL"}
    assert ours <= setting_aliases()


def test_dockerfile_runs_as_non_root(dockerfile):
    users = [args for word, args in dockerfile if word == "USER"]
    assert users and users[-1].split(":")[0] not in ("root", "0")
