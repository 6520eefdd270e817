"""The POV-Ray sandbox (issue 14, item 11): the scene filter ends comments where POV-Ray does,
and POV-Ray itself runs under bubblewrap, so a scene that reaches it anyway can neither read
the system nor write outside its folder. Real POV-Ray, real bubblewrap, real worker processes.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import textwrap
import time
import uuid
from contextlib import nullcontext
from pathlib import Path

import pytest

from shadowgt.errors import PovrayFailed, PovrayTimeout, SceneRejected
from shadowgt.povray import PovrayRunner
from shadowgt.sandbox import SANDBOX_UID, check_sandbox, sandboxed
from shadowgt.seccomp import CLONE, CLONE3, CLONE_NEW_FLAGS, DENIED, filter_program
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


@pytest.mark.timeout(60)  # without the PID namespace the sleepers keep POV-Ray's stderr open: a hang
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



# --- inside the sandbox: no capability, no mount, no device, no network (issue 26 item 9, issue 24 item 3)

HOST_PYTHON = "/usr/bin/python3"
"""Debian's python3: under /usr, which the sandbox binds read-only, so it runs inside as POV-Ray does."""

PROBE = textwrap.dedent("""\
    import ctypes, errno, json, os, socket, sys, threading
    libc = ctypes.CDLL(None, use_errno=True)
    def call(name, *args):
        r = getattr(libc, name)(*args)
        return "ok" if r >= 0 else errno.errorcode.get(ctypes.get_errno(), str(ctypes.get_errno()))
    out = {"uid": os.getuid(), "gid": os.getgid()}
    out["caps"] = {l.split(":")[0]: int(l.split()[1], 16) for l in open("/proc/self/status")
                   if l.startswith(("CapEff", "CapPrm", "CapBnd", "CapInh", "CapAmb"))}
    if sys.argv[3] == "confined":  # unconfined, a root worker would really mount and make the node
        os.mkdir("mnt")
        out["mount_tmpfs"] = call("mount", b"none", b"mnt", b"tmpfs", 0, None)
        out["mknod"] = call("mknod", b"null", 0o20666, os.makedev(1, 3))
    out["unshare_user"] = call("unshare", 0x10000000)
    out["keyctl"] = call("syscall", int(sys.argv[2]), 0, -3, 0)  # KEYCTL_GET_KEYRING_ID of the session keyring
    ran = []
    t = threading.Thread(target=ran.append, args=(1,)); t.start(); t.join()
    pid = os.fork()
    if pid == 0:
        os._exit(7)
    out["thread_and_fork"] = ran == [1] and os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) == 7
    s = socket.socket()
    s.settimeout(3)
    try:
        s.connect(("127.0.0.1", int(sys.argv[1])))
        out["connect"] = "connected"
    except OSError as e:
        out["connect"] = errno.errorcode.get(e.errno, str(e))
    print(json.dumps(out))
    """)


def probe(work: Path, port: int, *, sandbox: bool = True) -> dict:
    """Run PROBE with the host's python3, in the sandbox POV-Ray runs in (the same argv builder) or not."""
    (work / "probe.py").write_text(PROBE)
    keyctl = {"x86_64": 250, "aarch64": 219}[os.uname().machine]
    argv = [HOST_PYTHON, "probe.py", str(port), str(keyctl), "confined" if sandbox else "free"]
    with sandboxed(argv, work, HOST_PYTHON) if sandbox else nullcontext((argv, ())) as (args, fds):
        out = subprocess.run(args, cwd=work, capture_output=True, text=True, timeout=60, pass_fds=fds,
                             stdin=subprocess.DEVNULL, env={"PATH": "/usr/bin:/bin", "LANG": "C"})
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout)


@pytest.fixture()
def listener():
    """A TCP listener on the host's 127.0.0.1 (where the worker's Redis would be)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(8)
        yield s.getsockname()[1]


def test_inside_the_sandbox_there_is_no_capability_mount_or_device(tmp_path, listener):
    assert os.path.exists(HOST_PYTHON), "Debian's python3 is missing (the sandbox probe runs it)"
    inside = probe(tmp_path, listener)
    assert (inside["uid"], inside["gid"]) == (SANDBOX_UID, SANDBOX_UID), inside
    assert inside["caps"] == {"CapInh": 0, "CapPrm": 0, "CapEff": 0, "CapBnd": 0, "CapAmb": 0}, inside
    assert inside["mount_tmpfs"] == "EPERM" and inside["mknod"] == "EPERM", inside
    assert not (tmp_path / "null").exists()
    # What a renderer needs still works: threads and processes.
    assert inside["thread_and_fork"] is True
    if os.geteuid() == 0:
        # Unconfined, this root worker keeps every capability: the test can see the difference.
        (tmp_path / "free").mkdir()
        assert probe(tmp_path / "free", listener, sandbox=False)["caps"]["CapEff"] != 0


def test_the_seccomp_filter_refuses_what_an_unprivileged_process_may_do(tmp_path, listener):
    """keyctl and a new user namespace are allowed to any unprivileged process; the filter refuses them."""
    inside = probe(tmp_path, listener)
    assert inside["keyctl"] == "EPERM", inside
    assert inside["unshare_user"] == "EPERM", inside  # --disable-userns alone answers ENOSPC


def test_the_sandbox_has_no_network(tmp_path, listener):
    (tmp_path / "free").mkdir()
    # Unconfined, the same probe reaches the listener: a refusal inside means something.
    assert probe(tmp_path / "free", listener, sandbox=False)["connect"] == "connected"
    inside = probe(tmp_path, listener)
    assert inside["connect"] in ("ECONNREFUSED", "ENETUNREACH"), inside


def run_filter(program: bytes, arch: int, nr: int, arg0: int = 0) -> int:
    """A classic-BPF interpreter, enough for a seccomp filter: the action for one system call."""
    data = struct.pack("=iIQ6Q", nr, arch, 0, arg0, 0, 0, 0, 0, 0)
    ins = [struct.unpack("=HBBI", program[i:i + 8]) for i in range(0, len(program), 8)]
    pc, acc = 0, 0
    while True:
        code, jt, jf, k = ins[pc]
        if code == 0x20:
            acc = struct.unpack_from("=I", data, k)[0]
            pc += 1
        elif code in (0x15, 0x35, 0x45):
            hit = acc == k if code == 0x15 else acc >= k if code == 0x35 else bool(acc & k)
            pc += 1 + (jt if hit else jf)
        elif code == 0x06:
            return k
        else:
            raise AssertionError(f"instruction {code:#x} at {pc}")


@pytest.mark.parametrize("machine, arch, column", [("x86_64", 0xC000003E, 0), ("aarch64", 0xC00000B7, 1)])
def test_the_filter_program_denies_exactly_its_list(machine, arch, column):
    program = filter_program(machine)
    allow, eperm, enosys, kill = 0x7FFF0000, 0x50000 | errno.EPERM, 0x50000 | errno.ENOSYS, 0x80000000
    denied = {nrs[column] for nrs in DENIED.values() if nrs[column] is not None}
    for nr in range(0, 460):
        want = eperm if nr in denied else enosys if nr == CLONE3[column] else allow
        assert run_filter(program, arch, nr) == want, (machine, nr)
    assert run_filter(program, arch, CLONE[column], 0x003D0F00) == allow  # pthread_create's flags
    for flag in (0x00020000, 0x10000000, 0x20000000, 0x40000000):
        assert CLONE_NEW_FLAGS & flag and run_filter(program, arch, CLONE[column], 0x11 | flag) == eperm
    assert run_filter(program, 0x40000003, 1) == kill  # i386 (int 0x80): other numbers, other calls
    if machine == "x86_64":
        assert run_filter(program, arch, 0x40000000 | 1) == eperm  # the x32 ABI
    assert filter_program("riscv64") is None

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
