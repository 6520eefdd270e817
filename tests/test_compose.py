"""The container files agree with the code: docker-compose.yml and the Dockerfile are parsed here
(no container engine needed), every command and variable in them is checked against the real CLI
parser and :class:`shadowgt.settings.Settings`, and scripts/compose_podman.py (which runs the
compose file with podman in scripts/containers-test.sh, where the image is built and run for real)
is checked to translate it faithfully."""

from __future__ import annotations

import contextlib
import fnmatch
import importlib.util
import io
import json
import shlex
from pathlib import Path
from urllib.parse import urlparse

import pytest
import yaml

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.11 has it
    import tomli as tomllib

from shadowgt.cli import build_parser
from shadowgt.settings import Settings

ROOT = Path(__file__).resolve().parent.parent
COMPOSE = ROOT / "docker-compose.yml"
DOCKERFILE = ROOT / "Dockerfile"
DOCKERIGNORE = ROOT / ".dockerignore"
PYPROJECT = ROOT / "pyproject.toml"
OFFICIAL_BASE = "python:3.11-slim-bookworm"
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


def stages(instructions: list[tuple[str, str]]) -> list[list[tuple[str, str]]]:
    """The instructions of each build stage (each starts with its FROM)."""
    out: list[list[tuple[str, str]]] = []
    for word, args in instructions:
        if word == "FROM":
            out.append([])
        if out:
            out[-1].append((word, args))
    return out


def runs(stage) -> list[str]:
    return [args for word, args in stage if word == "RUN"]


def test_dockerfile_base_is_an_argument(dockerfile):
    # ARG before the first FROM, defaulting to the official image; every stage builds on it.
    assert dockerfile[0] == ("ARG", f"BASE_IMAGE={OFFICIAL_BASE}")
    froms = [args.split()[0] for word, args in dockerfile if word == "FROM"]
    assert froms and all(f == "${BASE_IMAGE}" for f in froms), froms


def test_dockerfile_installs_offline_from_a_wheelhouse(dockerfile):
    build, final = stages(dockerfile)[0], stages(dockerfile)[-1]
    assert ("ARG", "WHEELS=") in build, "WHEELS is a build argument, empty (online) by default"
    text = " ".join(runs(build))
    assert ("COPY", "${WHEELS:-pyproject.toml} /wheels/") in build
    assert "--no-index --find-links /wheels -c /src/constraints.txt -r /tmp/dependencies.txt" in text
    assert "pip install -c /src/constraints.txt -r /tmp/dependencies.txt" in text, "pinned as the host install is"
    assert "pip install --no-deps --no-index --find-links /wheels /src" in text
    assert "pip install --no-deps /src" in text, "the online branch installs the context from the index"
    # The dependencies are installed from pyproject.toml before the source arrives, so a source
    # change reuses that layer.
    steps = [f"{w} {a}" for w, a in build]
    deps = next(i for i, st in enumerate(steps) if "-r /tmp/dependencies.txt" in st)
    source = steps.index("COPY . /src")
    assert steps.index("COPY pyproject.toml constraints.txt /src/") < deps < source
    assert "python3 -m venv /opt/shadowgt" in text, "Debian's python3 refuses pip installs (PEP 668)"
    assert not any("[test]" in r for r in runs(build) + runs(final)), "the image installs no test extras"
    # The context (and its wheelhouse) stays in the build stage: only the venv is copied on.
    copies = [args for word, args in final if word == "COPY"]
    assert copies == ["--from=build /opt/shadowgt /opt/shadowgt"], copies
    env = {}
    for word, args in final:
        if word == "ENV":
            env.update(dockerfile_env(args))
    assert env["PATH"].startswith("/opt/shadowgt/bin:")


def test_dockerfile_runtime_has_povray_and_bubblewrap(dockerfile):
    final = stages(dockerfile)[-1]
    apt = [shlex.split(r.replace("&&", " ")) for r in runs(final) if "apt-get install" in r]
    assert apt and {"povray", "bubblewrap"} <= set(apt[0])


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
    users = [args for word, args in stages(dockerfile)[-1] if word == "USER"]
    assert users and users[-1].split(":")[0] not in ("root", "0")


def ignored(path: str, patterns: list[str]) -> bool:
    """Whether .dockerignore's patterns (last match wins, ! re-includes) leave ``path`` out."""
    out = False
    for pat in patterns:
        neg = pat.startswith("!")
        pat = pat[1:] if neg else pat
        pat = pat.strip("/")
        parts = path.split("/")
        prefixes = ["/".join(parts[:i]) for i in range(1, len(parts) + 1)]
        if any(fnmatch.fnmatchcase(p, pat) or (pat.startswith("**/") and fnmatch.fnmatchcase(p.split("/")[-1], pat[3:]))
               for p in prefixes):
            out = not neg
    return out


def test_the_ignore_helper():
    pats = ["data", "**/__pycache__", "*.egg-info", "bench/results"]
    assert ignored("data/x.png", pats) and ignored("shadowgt/__pycache__/a.pyc", pats)
    assert ignored("shadowgt.egg-info/PKG-INFO", pats) and ignored("bench/results/r.json", pats)
    assert not ignored("shadowgt/api.py", pats) and not ignored("bench/run.py", pats)


def test_build_context_holds_what_pyproject_installs():
    """`pip install /src` needs pyproject.toml, the readme it names, every package it lists and
    their package data; none of it may be left out of the build context."""
    patterns = [l.strip() for l in DOCKERIGNORE.read_text(encoding="utf-8").splitlines()
                if l.strip() and not l.startswith("#")]
    meta = tomllib.loads(PYPROJECT.read_text(encoding="utf-8"))
    needed = ["pyproject.toml", meta["project"]["readme"]]
    from setuptools import find_packages

    found_by = meta["tool"]["setuptools"]["packages"]["find"]  # what pip finds, as it finds it
    packages = find_packages(str(ROOT), include=found_by["include"])
    assert {"shadowgt", "service", "worker", "povtemplates"} <= set(packages), packages
    for pkg in packages:
        d = ROOT / pkg.replace(".", "/")
        assert (d / "__init__.py").is_file() or d.is_dir(), pkg
        needed += [str(p.relative_to(ROOT)) for p in d.glob("*.py")]
    for pkg, globs in meta["tool"]["setuptools"]["package-data"].items():
        for g in globs:
            found = [str(p.relative_to(ROOT)) for p in (ROOT / pkg.replace(".", "/")).glob(g) if p.is_file()]
            assert found, f"package data {pkg}/{g} matches nothing"
            needed += found
    left_out = [n for n in needed if ignored(n, patterns)]
    assert not left_out, f".dockerignore leaves out what the install needs: {left_out[:5]}"
    for big in (".venv", "data", ".git"):
        assert ignored(f"{big}/x", patterns), f"{big}/ should stay out of the build context"


# --- (g) confinement of the containers --------------------------------------------------


def test_workers_reach_redis_and_nothing_else(compose, services):
    nets = compose.get("networks") or {}
    worker_nets = services["worker"].get("networks") or ["default"]
    assert all((nets.get(n) or {}).get("internal") for n in worker_nets), "a worker's networks must be internal"
    assert set(worker_nets) <= set(services["redis"].get("networks") or ["default"])
    api_nets = services["api"].get("networks") or ["default"]
    assert set(worker_nets) & set(api_nets) or set(services["redis"].get("networks") or ["default"]) & set(api_nets)
    assert any(not (nets.get(n) or {}).get("internal") for n in api_nets), "the API's published port needs a routed network"


@pytest.mark.parametrize("name", APP_SERVICES)
def test_app_containers_are_confined(services, name):
    svc = services[name]
    assert svc.get("read_only") is True
    assert "ALL" in (svc.get("cap_drop") or [])
    assert not svc.get("cap_add") and not svc.get("privileged")
    assert "no-new-privileges:true" in (svc.get("security_opt") or [])
    assert "user" not in svc, "the image's non-root user"


def test_worker_grants_the_sandbox_only_its_proc_mount(services):
    # bwrap mounts a fresh /proc for its PID namespace; the engine's masked /proc paths forbid it
    # (checked for real in scripts/containers-test.sh). Nothing broader than that is granted.
    opts = services["worker"].get("security_opt") or []
    assert "systempaths=unconfined" in opts
    assert not any(o.startswith(("seccomp", "apparmor", "label")) for o in opts)
    assert "systempaths=unconfined" not in (services["api"].get("security_opt") or [])


# --- (h) the podman translation ------------------------------------------------------------


def load_translator():
    spec = importlib.util.spec_from_file_location("compose_podman", ROOT / "scripts" / "compose_podman.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def cp():
    return load_translator()


def opt_values(args: list[str], opt: str) -> list[str]:
    return [args[i + 1] for i, a in enumerate(args) if a == opt]


def test_translation_of_the_compose_file(cp):
    data = cp.load(COMPOSE, {"SHADOWGT_API_PORT": "18080"})
    cmds = cp.up_commands(data, "p", "img:tag", {"worker": 2})
    runs_ = [c for c in cmds if c[1] == "run"]
    names = [opt_values(c, "--name")[0] for c in runs_]
    assert names == ["p_redis_1", "p_api_1", "p_worker_1", "p_worker_2"]
    creates = [c for c in cmds if c[1] in ("volume", "network")]
    assert ["podman", "network", "create", "--label", f"{cp.LABEL}=p", "--internal", "p_backend"] in creates
    assert ["podman", "volume", "create", "--label", f"{cp.LABEL}=p", "p_shadowgt-data"] in creates
    api, worker = runs_[1], runs_[2]
    assert opt_values(api, "--publish") == ["18080:8000"]
    assert opt_values(worker, "--network") == ["p_backend:alias=worker"]
    assert sorted(opt_values(api, "--network")) == ["p_backend:alias=api", "p_frontend:alias=api"]
    assert "--read-only" in worker and opt_values(worker, "--cap-drop") == ["ALL"]
    assert opt_values(worker, "--security-opt") == ["systempaths=unconfined", "no-new-privileges:true"]
    assert opt_values(worker, "--shm-size") == ["1gb"] and "--no-healthcheck" in worker
    assert opt_values(worker, "--volume") == ["p_shadowgt-data:/data"]
    assert worker[worker.index("img:tag") + 1:] == ["shadowgt", "worker"]
    redis = runs_[0]
    assert json.loads(opt_values(redis, "--health-cmd")[0]) == ["redis-cli", "ping"]
    assert opt_values(redis, "--health-retries") == ["10"]
    assert redis[redis.index("redis:7") + 1:] == ["redis-server", "--appendonly", "yes"]
    # Every key of every service in the file reaches podman or is handled by `up`.
    assert cp.load(COMPOSE, {})["services"]["api"]["ports"] == ["8000:8000"]


def test_translation_refuses_what_it_does_not_know(cp, tmp_path):
    data = yaml.safe_load(COMPOSE.read_text(encoding="utf-8"))
    data["services"]["worker"]["privileged"] = True
    f = tmp_path / "c.yml"
    f.write_text(yaml.safe_dump(data))
    with pytest.raises(cp.ComposeError, match="privileged"):
        cp.load(f, {})
    data["services"]["worker"].pop("privileged")
    data["services"]["worker"]["networks"] = ["elsewhere"]
    f.write_text(yaml.safe_dump(data))
    with pytest.raises(cp.ComposeError, match="elsewhere"):
        cp.load(f, {})


def test_interpolation_and_health_options(cp):
    assert cp.interpolate("${A:-8000}:8000", {}) == "8000:8000"
    assert cp.interpolate("${A:-8000}:8000", {"A": ""}) == "8000:8000"
    assert cp.interpolate("${A:-8000}:8000", {"A": "9"}) == "9:8000"
    assert cp.interpolate("x${A}y", {"A": "1"}) == "x1y"
    with pytest.raises(cp.ComposeError):
        cp.interpolate("${A}", {})
    assert cp.health_args({"disable": True}) == ["--no-healthcheck"]
    assert cp.health_args({"test": ["CMD-SHELL", "redis-cli ping | grep PONG"]}) == ["--health-cmd", "redis-cli ping | grep PONG"]
    assert cp.health_args({"test": ["NONE"]}) == ["--no-healthcheck"]
    with pytest.raises(cp.ComposeError):
        cp.health_args({"test": ["SHELL", "x"]})


def test_start_order_follows_depends_on(cp):
    services = {"c": {"depends_on": ["b"]}, "b": {"depends_on": {"a": {"condition": "service_healthy"}}}, "a": {}}
    assert cp.start_order(services) == ["a", "b", "c"]
    with pytest.raises(cp.ComposeError, match="cycle"):
        cp.start_order({"a": {"depends_on": ["b"]}, "b": {"depends_on": ["a"]}})


def test_ci_runs_the_container_check():
    lines = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert "bash scripts/containers-test.sh" in lines
    assert lines.index("bash scripts/containers-test.sh") > lines.index("bash scripts/test.sh")


# --- (i) the container check's own comparison --------------------------------------------------


def load_check():
    spec = importlib.util.spec_from_file_location("containers_check", ROOT / "scripts" / "containers_check.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def png(a) -> bytes:
    import numpy as np
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.asarray(a, dtype=np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def test_mask_comparison_finds_every_kind_of_difference(tmp_path):
    import zipfile

    import numpy as np

    check = load_check()
    masks = {f"{i:06d}.png": np.where(np.arange(12).reshape(3, 4) > i, 255, 0) for i in range(3)}
    (tmp_path / "masks").mkdir()
    for name, a in masks.items():
        (tmp_path / "masks" / name).write_bytes(png(a))

    def archive(members: list[tuple[str, bytes]]) -> zipfile.ZipFile:
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as z:
            for name, data in members:
                z.writestr(name, data)
        return zipfile.ZipFile(io.BytesIO(buf.getvalue()))

    same = [(f"masks/{n}", png(a)) for n, a in masks.items()]
    ok = check.compare_masks(tmp_path, archive(same))
    assert ok["problems"] == [] and ok["masks_pixel_identical"] == 3 and ok["masks_byte_identical"] == 3
    flipped = masks["000001.png"].copy()
    flipped[2, 3] = 255 - flipped[2, 3]
    one_pixel = same[:1] + [("masks/000001.png", png(flipped))] + same[2:]
    assert "1 masks differ" in " ".join(check.compare_masks(tmp_path, archive(one_pixel))["problems"])
    assert "names differ" in " ".join(check.compare_masks(tmp_path, archive(same[:2]))["problems"])
    with pytest.warns(UserWarning, match="Duplicate name"):
        twice = archive(same + same[:1])
    assert "twice" in " ".join(check.compare_masks(tmp_path, twice)["problems"])
