#!/usr/bin/env bash
# Build the container image offline and run the stack from docker-compose.yml for real (podman,
# as root, on Debian 12; .ci/run calls it after the tests). No container registry is needed:
#   1. podman, runc, mmdebstrap, netavark from Debian's packages (when missing);
#   2. a private podman configuration (CONTAINERS_CONF; the host's /etc/containers is not touched);
#   3. a Debian bookworm base from mmdebstrap, `podman import`ed (tarball cached);
#   4. a wheelhouse for the base's Python made with Debian's python3 on the host (cached, keyed by
#      pyproject.toml and the Python version);
#   5. the image from the Dockerfile (BASE_IMAGE, WHEELS) and a stand-in redis:7 (Debian's
#      redis-server) unless a redis:7 image is already there;
#   6. redis, the API and 2 workers as containers (scripts/compose_podman.py), the worker's
#      sandbox and confinement checked from inside;
#   7. the paper's cylinder (31 frames, 160x120) through the API, masks compared pixel for pixel
#      with `shadowgt render` on the host; then 121 frames (15:00-17:00) with one busy worker
#      container SIGKILLed mid-job: the job must still finish with every frame exactly once and
#      right (compared with the host again);
#   8. everything the run started (containers, volumes, networks, scratch files) removed, also on
#      failure. Images stay as the build cache.
# Environment: SHADOWGT_CONTAINERS_CACHE (default /var/cache/shadowgt-containers),
# SHADOWGT_PYTHON (the host Python with shadowgt; default the active venv, else .venv/),
# SHADOWGT_DEBIAN_MIRROR (mmdebstrap's mirror; a lab's own Debian mirror).
set -euo pipefail
cd "$(dirname "$0")/.."
root="$(pwd)"

cache="${SHADOWGT_CONTAINERS_CACHE:-/var/cache/shadowgt-containers}"
project=shadowgt-ci
base_image=localhost/shadowgt-base:bookworm
image=localhost/shadowgt:containers-test
redis_image=redis:7
suite=bookworm

declare -a phases=()
t_all=$(date +%s.%N)
t_phase=$t_all
phase_done() {  # phase_done NAME: record the time since the previous phase ended
  local now; now=$(date +%s.%N)
  phases+=("$1=$(printf '%.1f' "$(echo "$now - $t_phase" | bc)")s")
  echo "containers-test: $1 done in ${phases[-1]#*=}" >&2
  t_phase=$now
}

# --- 1. packages ----------------------------------------------------------------------------
need=()
for pkg in podman runc mmdebstrap netavark aardvark-dns iptables bc; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q >/dev/null
  apt-get install -y -q --no-install-recommends "${need[@]}" >/dev/null
fi

if [ -n "${SHADOWGT_PYTHON:-}" ]; then
  py="$SHADOWGT_PYTHON"
elif [ -n "${VIRTUAL_ENV:-}" ] && [ -x "$VIRTUAL_ENV/bin/python" ]; then
  py="$VIRTUAL_ENV/bin/python"
else
  [ -x .venv/bin/python ] || bash scripts/install.sh
  py="$root/.venv/bin/python"
fi
phase_done packages

# --- 2. podman's configuration, private to this run -------------------------------------------
# crun refuses this kind of host's hybrid cgroups (runc does not); without systemd the cgroup
# manager is cgroupfs and events go to a file; podman's default ulimits are refused here.
mkdir -p "$cache"
export CONTAINERS_CONF="$cache/containers.conf"
cat >"$CONTAINERS_CONF" <<'EOF'
# Written by shadowgt's scripts/containers-test.sh; read only through CONTAINERS_CONF.
[containers]
default_ulimits = []
[engine]
runtime = "runc"
cgroup_manager = "cgroupfs"
events_logger = "file"
[network]
network_backend = "netavark"
EOF

scratch="$(mktemp -d /tmp/shadowgt-containers-XXXXXX)"
cleanup() {
  local rc=$?
  "$py" scripts/compose_podman.py down --project "$project" || true
  rm -rf "$scratch"
  if [ $rc -ne 0 ]; then echo "containers-test: FAILED (status $rc); containers, volumes and networks removed" >&2; fi
  exit $rc
}
trap cleanup EXIT
trap 'exit 130' INT TERM
"$py" scripts/compose_podman.py down --project "$project"  # leftovers of a run that was killed
phase_done podman-config

# --- 3. base image ----------------------------------------------------------------------------
tarball="$cache/base-$suite.tar"
if [ ! -s "$tarball" ]; then
  mmdebstrap --quiet --format=tar --variant=minbase --include=python3,python3-venv "$suite" "$tarball.part" \
    ${SHADOWGT_DEBIAN_MIRROR:+"$SHADOWGT_DEBIAN_MIRROR"}  # default: deb.debian.org with updates and security
  mv "$tarball.part" "$tarball"
fi
base_sha="$(sha256sum "$tarball" | cut -c1-16)"
# Re-import only a changed tarball: a new import is a new image, which would void the build cache.
if [ "$(podman image inspect --format '{{index .Labels "io.shadowgt.base.sha256"}}' "$base_image" 2>/dev/null)" != "$base_sha" ]; then
  podman import --quiet --change "LABEL io.shadowgt.base.sha256=$base_sha" "$tarball" "$base_image" >/dev/null
fi
phase_done base

# --- 4. wheelhouse ------------------------------------------------------------------------------
image_python="$(podman run --rm --pull never --network none "$base_image" python3 -c 'import platform; print(platform.python_version())')"
host_python="$(/usr/bin/python3 -c 'import platform; print(platform.python_version())')"
if [ "$image_python" != "$host_python" ]; then
  # Wheel choice depends on the exact version (redis needs async-timeout below 3.11.3).
  echo "containers-test: the base has Python $image_python, the host's /usr/bin/python3 is $host_python" >&2
  exit 1
fi
key="$(cat pyproject.toml constraints.txt <(echo "$image_python $(uname -m)") | sha256sum | cut -c1-16)"
wheels="$cache/wheels/$key"
if [ ! -f "$wheels/.complete" ]; then
  rm -rf "$wheels" "$cache/venv-$image_python"
  /usr/bin/python3 -m venv "$cache/venv-$image_python" 2>/dev/null || {
    apt-get install -y -q --no-install-recommends python3-venv >/dev/null
    /usr/bin/python3 -m venv "$cache/venv-$image_python"; }
  # shadowgt's own wheel is left out (the image builds it from the context); setuptools and wheel
  # are what its build backend needs inside an offline build, the docs extra what builds the guide.
  "$cache/venv-$image_python/bin/python" -m pip wheel --quiet --disable-pip-version-check -c constraints.txt \
    --wheel-dir "$wheels" ".[docs]" setuptools wheel >"$scratch/wheel.log" 2>&1 || { tail -30 "$scratch/wheel.log" >&2; exit 1; }
  rm -f "$wheels"/shadowgt-*.whl
  touch "$wheels/.complete"
fi
phase_done wheelhouse

# --- 5. images ------------------------------------------------------------------------------------
# The build context: the checkout's files that git tracks or would track (no .venv, no data/),
# and the wheelhouse as wheels/.
ctx="$scratch/context"
mkdir -p "$ctx"
git ls-files -z --cached --others --exclude-standard | tar --null -T - -cf - | tar -xf - -C "$ctx"
cp -r "$wheels" "$ctx/wheels"
t_build=$(date +%s.%N)
podman build --quiet --format docker --pull=never --build-arg "BASE_IMAGE=$base_image" --build-arg WHEELS=wheels \
  --tag "$image" "$ctx" >"$scratch/build.log" 2>&1 || { tail -30 "$scratch/build.log" >&2; exit 1; }
build_s=$(printf '%.1f' "$(echo "$(date +%s.%N) - $t_build" | bc)")
image_mb=$(( $(podman image inspect --format '{{.Size}}' "$image") / 1000000 ))
if ! podman image exists "$redis_image"; then
  # No registry: Debian's redis-server (7.0) as redis:7. The official image builds redis with
  # protected mode off (its network keeps others out), so the stand-in turns it off too.
  mkdir -p "$scratch/redis"
  cat >"$scratch/redis/Containerfile" <<'EOF'
ARG BASE_IMAGE
FROM ${BASE_IMAGE}
RUN apt-get update && apt-get install -y --no-install-recommends redis-server \
    && rm -rf /var/lib/apt/lists/* && mkdir -p /data && chown redis:redis /data \
    && printf '#!/bin/sh\nif [ "$1" = redis-server ]; then set -- "$@" --protected-mode no; fi\nexec "$@"\n' \
       >/usr/local/bin/standin-entrypoint && chmod 755 /usr/local/bin/standin-entrypoint
WORKDIR /data
USER redis
ENTRYPOINT ["/usr/local/bin/standin-entrypoint"]
CMD ["redis-server"]
EOF
  podman build --quiet --format docker --pull=never --label io.shadowgt.standin=redis \
    --build-arg "BASE_IMAGE=$base_image" --tag "localhost/$redis_image" "$scratch/redis" >"$scratch/redis.log" 2>&1 \
    || { tail -30 "$scratch/redis.log" >&2; exit 1; }
fi
phase_done images

# --- 6. the stack -------------------------------------------------------------------------------
port="$("$py" -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
SHADOWGT_API_PORT="$port" "$py" scripts/compose_podman.py up --project "$project" --build-image "$image" \
  --scale worker=2 2>"$scratch/up.log" || { cat "$scratch/up.log" >&2; exit 1; }
api="http://127.0.0.1:$port"
w1="${project}_worker_1"
# What the compose file promises for a worker, checked from inside it.
podman exec "$w1" sh -c '[ "$(id -u)" = 10001 ]' || { echo "containers-test: the worker runs as $(podman exec "$w1" id)" >&2; exit 1; }
if podman exec "$w1" touch /opt/shadowgt/x 2>/dev/null; then echo "containers-test: the worker's root fs is writable" >&2; exit 1; fi
if podman exec "$w1" python3 -c 'import socket; socket.create_connection(("deb.debian.org", 80), timeout=3)' 2>/dev/null; then
  echo "containers-test: a worker reaches the internet" >&2; exit 1
fi
podman exec "$w1" python3 -c 'import redis; assert redis.Redis(host="redis").ping()'
# The POV-Ray sandbox's namespaces (user, PID with its own /proc, network) work in the container.
podman exec "$w1" bwrap --ro-bind / / --dev /dev --proc /proc --unshare-user --unshare-pid --unshare-net \
  --die-with-parent --new-session true || { echo "containers-test: bubblewrap cannot run in the worker container" >&2; exit 1; }
phase_done stack-up

field() {  # field JSON EXPR: EXPR evaluated over the JSON object's keys
  "$py" -c 'import json,sys; d=json.loads(sys.argv[1]); print(eval(sys.argv[2], {}, d))' "$1" "$2"; }

# --- 7. jobs against host renders ----------------------------------------------------------------
"$py" scripts/containers_check.py request --end 15:30 --width 160 --height 120 >"$scratch/small.json"
"$py" scripts/containers_check.py request --end 17:00 --width 160 --height 120 >"$scratch/long.json"
t0=$(date +%s.%N)
"$py" -m shadowgt.cli render "$scratch/small.json" --out "$scratch/host-small" 2>/dev/null
host_small_s=$(printf '%.1f' "$(echo "$(date +%s.%N) - $t0" | bc)")
t0=$(date +%s.%N)
"$py" -m shadowgt.cli render "$scratch/long.json" --out "$scratch/host-long" 2>/dev/null
host_long_s=$(printf '%.1f' "$(echo "$(date +%s.%N) - $t0" | bc)")
phase_done host-renders

small="$("$py" scripts/containers_check.py job --api "$api" --request "$scratch/small.json" \
  --host-out "$scratch/host-small" --work "$scratch/job-small")"
echo "containers-test: 31 frames: $small" >&2
phase_done job

long="$("$py" scripts/containers_check.py job --api "$api" --request "$scratch/long.json" \
  --host-out "$scratch/host-long" --work "$scratch/job-long" --kill-worker "${project}_worker_")"
echo "containers-test: $(field "$long" frames) frames, a worker killed: $long" >&2
phase_done job-kill

# --- 8. teardown (the trap does it again on failure) ------------------------------------------------
"$py" scripts/compose_podman.py down --project "$project"
left="$(podman ps --all --quiet --filter "label=io.shadowgt.compose.project=$project"; \
        podman volume ls --quiet --filter "label=io.shadowgt.compose.project=$project"; \
        podman network ls --quiet --filter "label=io.shadowgt.compose.project=$project")"
[ -z "$left" ] || { echo "containers-test: left behind: $left" >&2; exit 1; }
phase_done teardown

total_s=$(printf '%.0f' "$(echo "$(date +%s.%N) - $t_all" | bc)")
echo "containers-test: OK in ${total_s} s: ${phases[*]}; build ${build_s} s, image ${image_mb} MB;" \
  "$(field "$small" frames) frames: containers $(field "$small" job_s) s vs host render ${host_small_s} s;" \
  "$(field "$long" frames) frames with $(field "$long" 'killed["container"]') killed at" \
  "$(field "$long" 'killed["frames_done_at_kill"]') frames (restarted $(field "$long" 'killed["restarts"]') times):" \
  "containers $(field "$long" job_s) s vs host render ${host_long_s} s;" \
  "masks pixel-identical $(field "$small" masks_pixel_identical)/$(field "$small" frames)" \
  "and $(field "$long" masks_pixel_identical)/$(field "$long" frames)" \
  "(byte-identical $(field "$small" masks_byte_identical), $(field "$long" masks_byte_identical))"
