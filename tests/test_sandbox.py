"""The POV-Ray sandbox (issue 14, item 11): the scene filter ends comments where POV-Ray does,
and POV-Ray itself runs under bubblewrap, so a scene that reaches it anyway can neither read
the system nor write outside its folder. Real POV-Ray, real bubblewrap, real worker processes.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import pytest

from shadowgt.errors import PovrayFailed, PovrayTimeout, SceneRejected
from shadowgt.povray import PovrayRunner
from shadowgt.sandbox import check_sandbox
from tests.proctree import with_argument
from tests.stack import ROOT, stack_env, start_worker, stop_process, wait_for

CAMERA = "camera { location <0,0,-3> look_at 0 }\n"


@pytest.fixture(scope="module", autouse=True)
def _bwrap_present():
    # The sandbox tests need bubblewrap: fail loudly, never skip.
    assert check_sandbox("bwrap") is None, check_sandbox("bwrap")


# --- the filter -----------------------------------------------------------------------------


@pytest.mark.parametrize("scene", [
    # POV-Ray ends a // comment at CR: the directive after it runs.
    '// x\r#fopen F "/etc/hostname" read\n',
    '// x\r#fopen F concat(chr(47), chr(101)) read\n',
    # A block comment the filter and POV-Ray (which nests them) read differently.
    '/* a /* b */ #fopen F "/tmp/x" write */\n',
    # Control characters and non-ASCII: never in a template, so never in a scene.
    'sphere { 0, 1 }\x0c\n', 'sphere { 0, 1 }\x00\n', 'sphere { 0, 1 }\x0b\n', 'sphere\t{ 0, 1 }\n',
    'sphere { 0, 1 } // \u2028\n',
], ids=["cr-comment-string", "cr-comment-chr", "nested-block", "form-feed", "nul", "vtab", "tab", "unicode-sep"])
def test_the_filter_refuses_what_povray_would_read_differently(scene, tmp_path):
    spy = tmp_path / "ran"
    fake = tmp_path / "povray"
    fake.write_text(f"#!/bin/sh\ntouch {spy}\nexit 1\n")
    fake.chmod(0o755)
    with pytest.raises(SceneRejected):
        PovrayRunner(povray=str(fake), sandbox="off").render_batch(scene, 1, 8, 6)
    assert not spy.exists()


def test_template_words_alone_pass_the_filter(tmp_path):
    """The cases above fail for their trick alone: the same text without it passes."""
    from povtemplates import foreign_words

    assert foreign_words("sphere { 0, 1 }\n// a comment\n/* another */\n") == []


def test_a_line_comment_ends_at_carriage_return_as_in_povray():
    from povtemplates import _words

    assert "#fopen" in _words("// x\r#fopen F")
    assert "#fopen" not in _words("// x #fopen F\n")


# --- the sandbox, with the filter bypassed ----------------------------------------------------

READ_HOSTNAME = textwrap.dedent("""\
    #version 3.7;
    #declare C = 0;
    #if (file_exists("/etc/hostname"))
    #fopen F "/etc/hostname" read
    #fclose F
    #declare C = 1;
    #end
    background { rgb C }
    """) + CAMERA


def test_a_scene_cannot_read_etc_hostname():
    assert Path("/etc/hostname").is_file()
    # Unconfined, POV-Ray opens it (the scene paints its background white): the hole is real.
    [free] = PovrayRunner(sandbox="off").run_unfiltered(READ_HOSTNAME, 1, 4, 3)
    assert free.min() == 1.0
    [boxed] = PovrayRunner(sandbox="bwrap").run_unfiltered(READ_HOSTNAME, 1, 4, 3)
    assert boxed.max() == 0.0
    # And opening it outright fails in the sandbox.
    with pytest.raises(PovrayFailed):
        PovrayRunner(sandbox="bwrap").run_unfiltered('#version 3.7;\n#fopen F "/etc/hostname" read\n#fclose F\n'
                                                     + CAMERA, 1, 4, 3)


def write_scene(target: str) -> str:
    return f'#version 3.7;\n#fopen W "{target}" write\n#write (W, "escaped")\n#fclose W\nbackground {{ rgb 1 }}\n' + CAMERA


def test_a_scene_writes_nowhere_but_its_folder(tmp_path):
    tag = uuid.uuid4().hex
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    targets = {
        f"/tmp/shadowgt-escape-{tag}": Path(f"/tmp/shadowgt-escape-{tag}"),
        f"/var/tmp/shadowgt-escape-{tag}": Path(f"/var/tmp/shadowgt-escape-{tag}"),
        f"../shadowgt-escape-{tag}": scratch / f"shadowgt-escape-{tag}",   # beside its folder
        f"{tmp_path}/shadowgt-escape-{tag}": tmp_path / f"shadowgt-escape-{tag}",
        f"/shadowgt-escape-{tag}": Path(f"/shadowgt-escape-{tag}"),
        f"/dev/shm/shadowgt-escape-{tag}": Path(f"/dev/shm/shadowgt-escape-{tag}"),
    }
    runner = PovrayRunner(sandbox="bwrap", scratch_dir=str(scratch))
    try:
        for target, where in targets.items():
            with pytest.raises(PovrayFailed):
                runner.run_unfiltered(write_scene(target), 1, 4, 3)
            assert not where.exists(), target
        # Its own folder stays writable: the same scene writing there renders.
        [img] = runner.run_unfiltered(write_scene("inside.txt"), 1, 4, 3)
        assert img.min() == 1.0
        # Unconfined, the same scene does escape: the test can see an escape.
        PovrayRunner(sandbox="off", scratch_dir=str(scratch)).run_unfiltered(write_scene(f"../shadowgt-escape-{tag}"),
                                                                             1, 4, 3)
        assert (scratch / f"shadowgt-escape-{tag}").read_text().strip() == "escaped"
    finally:
        for where in targets.values():
            if where.exists():
                where.unlink()


def sleeper(tmp_path: Path, marker: str) -> Path:
    """A stand-in POV-Ray that starts a child and waits: what must die is the whole tree."""
    fake = tmp_path / "povray-sleeps"
    fake.write_text(f"#!/bin/sh\nsleep {marker} &\nsleep {marker}\n")
    fake.chmod(0o755)
    return fake


def test_a_timeout_kills_the_whole_sandboxed_tree(tmp_path):
    marker = f"{600 + uuid.uuid4().int % 1000}.{os.getpid() % 97}"
    runner = PovrayRunner(povray=str(sleeper(tmp_path, marker)), sandbox="bwrap", timeout_s=1, per_frame_timeout_s=0)
    wait_for(lambda: not with_argument(marker), 1, what="no sleeper yet")
    with pytest.raises(PovrayTimeout):
        runner.run_unfiltered(CAMERA, 1, 4, 3)
    wait_for(lambda: not with_argument(marker), 2, interval_s=0.05, what="the sandboxed processes to be gone")


def test_povray_dies_with_the_process_that_started_it(tmp_path):
    marker = f"{600 + uuid.uuid4().int % 1000}.{os.getpid() % 89}"
    fake = sleeper(tmp_path, marker)
    code = (f"from shadowgt.povray import PovrayRunner\n"
            f"PovrayRunner(povray={str(fake)!r}, sandbox='bwrap', timeout_s=600).run_unfiltered('x', 1, 4, 3)\n")
    parent = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    try:
        wait_for(lambda: len(with_argument(marker)) == 2, 30, what="the sandboxed sleepers to start")
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=10)
        wait_for(lambda: not with_argument(marker), 2, interval_s=0.05, what="POV-Ray to die with its parent")
    finally:
        if parent.poll() is None:
            parent.kill()


# --- the worker: refuse to start without a sandbox, say so when it is off ------------------------


def failing_bwrap(tmp_path: Path) -> Path:
    """A PATH folder whose ``bwrap`` cannot set up a sandbox (as in a container without user namespaces)."""
    bindir = tmp_path / "bin"
    bindir.mkdir()
    (bindir / "bwrap").write_text("#!/bin/sh\necho 'bwrap: No permissions to creating new namespace' >&2\nexit 1\n")
    (bindir / "bwrap").chmod(0o755)
    return bindir


def test_the_worker_refuses_to_start_where_the_sandbox_cannot_run(stack):
    client, worker, data, tmp = stack
    env = stack_env(client.app.state.settings.redis_url, data,
                    PATH=f"{failing_bwrap(tmp)}:{os.environ['PATH']}")
    log = tmp / "refused.log"
    p = start_worker(env, log=log)
    assert p.wait(timeout=60) == 3
    text = log.read_text()
    assert "refusing to start" in text and "SHADOWGT_SANDBOX=off" in text and "No permissions" in text
    h = client.get("/healthz").json()
    assert h["sandbox"] == "bwrap" and h["workers_by_sandbox"] == {"bwrap": 0, "off": 0} and h["warnings"] == []


def test_with_the_sandbox_off_the_worker_starts_and_says_so(stack):
    client, worker, data, tmp = stack
    log = tmp / "off.log"
    env = stack_env(client.app.state.settings.redis_url, data, SHADOWGT_SANDBOX="off",
                    PATH=f"{failing_bwrap(tmp)}:{os.environ['PATH']}")
    p = start_worker(env, log=log)
    try:
        h = wait_for(lambda: (lambda h: h if h["workers_by_sandbox"]["off"] == 1 else None)(client.get("/healthz").json()),
                     60, what="the worker to register")
        assert p.poll() is None
        assert any("without a sandbox" in w for w in h["warnings"])
        assert "WITHOUT a sandbox" in log.read_text()
    finally:
        stop_process(p)


def test_a_sandboxed_worker_shows_in_healthz(stack):
    client, worker, data, tmp = stack
    worker()
    h = wait_for(lambda: (lambda h: h if h["workers_by_sandbox"]["bwrap"] == 1 else None)(client.get("/healthz").json()),
                 60, what="the worker to register")
    assert h["workers_by_sandbox"]["off"] == 0 and h["warnings"] == []
