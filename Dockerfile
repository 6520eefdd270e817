# shadowgt: the API (default command) and the render worker (`shadowgt worker`) share this image.
#
# Online:  docker build -t shadowgt .
# Offline (no registry, no package index; see docs/containers.md, "Building offline"):
#   podman build --build-arg BASE_IMAGE=localhost/shadowgt-base:bookworm --build-arg WHEELS=wheels -t shadowgt .
# where BASE_IMAGE is any Debian 12 image with python3 and python3-venv (mmdebstrap + podman
# import makes one) and wheels/ in the build context holds every wheel `pip install .` needs,
# setuptools and wheel included, built for the base's Python (Debian's is 3.11.2).
ARG BASE_IMAGE=python:3.11-slim-bookworm

# --- build: the package and its dependencies into a virtual environment -------------------
# Debian's own python3 refuses pip installs (PEP 668), the official image's does not; a venv
# works on both. The build context (with any wheelhouse) stays in this stage only.
FROM ${BASE_IMAGE} AS build
ARG WHEELS=
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1
RUN python3 -m venv /opt/shadowgt
# The dependencies first, from pyproject.toml and the pinned versions (constraints.txt) alone, so
# that a change to the source reuses this (slow) layer. Without a wheelhouse the COPY below copies pyproject.toml to /wheels, harmless.
COPY pyproject.toml constraints.txt /src/
COPY ${WHEELS:-pyproject.toml} /wheels/
RUN python3 -c 'import tomllib; print("\n".join(tomllib.load(open("/src/pyproject.toml", "rb"))["project"]["dependencies"]))' \
        >/tmp/dependencies.txt \
    && if [ -n "$WHEELS" ]; then \
        /opt/shadowgt/bin/pip install --no-index --find-links /wheels -c /src/constraints.txt -r /tmp/dependencies.txt; \
    else \
        /opt/shadowgt/bin/pip install -c /src/constraints.txt -r /tmp/dependencies.txt; \
    fi
COPY . /src
RUN if [ -n "$WHEELS" ]; then \
        /opt/shadowgt/bin/pip install --no-deps --no-index --find-links /wheels /src; \
    else \
        /opt/shadowgt/bin/pip install --no-deps /src; \
    fi \
    && /opt/shadowgt/bin/pip check
# The guide, served by the API at /guide/ (docs/, mkdocs.yml): built here by MkDocs from a venv of its
# own (pyproject.toml's docs extra), which stays in this stage, so no documentation tool reaches the
# runtime image. The build hooks import shadowgt and service from /opt/shadowgt; the site goes to
# <prefix>/share/shadowgt/guide, where service/routes/guide.py looks in an installed package.
RUN python3 -m venv /opt/docs \
    && python3 -c 'import tomllib; print("\n".join(tomllib.load(open("/src/pyproject.toml", "rb"))["project"]["optional-dependencies"]["docs"]))' \
        >/tmp/docs.txt \
    && if [ -n "$WHEELS" ]; then \
        /opt/docs/bin/pip install --no-index --find-links /wheels -c /src/constraints.txt -r /tmp/docs.txt; \
    else \
        /opt/docs/bin/pip install -c /src/constraints.txt -r /tmp/docs.txt; \
    fi \
    && cd /src \
    && PYTHONPATH="$(/opt/shadowgt/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')" \
        /opt/docs/bin/mkdocs build --quiet --site-dir /opt/shadowgt/share/shadowgt/guide

# --- runtime --------------------------------------------------------------------------------
FROM ${BASE_IMAGE}

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PATH=/opt/shadowgt/bin:$PATH

# POV-Ray 3.7 from Debian's packages (the scenes use no include files, so no recommends);
# bubblewrap for the worker's POV-Ray sandbox (SHADOWGT_SANDBOX; see docker-compose.yml).
RUN apt-get update \
    && apt-get install -y --no-install-recommends povray bubblewrap \
    && rm -rf /var/lib/apt/lists/*

COPY --from=build /opt/shadowgt /opt/shadowgt

# A non-root user; /data belongs to it so a fresh named volume mounted there inherits the owner.
RUN groupadd --system --gid 10001 shadowgt \
    && useradd --system --uid 10001 --gid shadowgt --create-home --home-dir /home/shadowgt shadowgt \
    && mkdir -p /data \
    && chown shadowgt:shadowgt /data

ENV SHADOWGT_DATA_DIR=/data
VOLUME /data

USER shadowgt
WORKDIR /home/shadowgt

EXPOSE 8000

# For the API: /healthz answers 503 (urlopen raises) when Redis or POV-Ray is unreachable.
# Workers serve no HTTP; docker-compose.yml disables this check for them.
HEALTHCHECK --interval=30s --timeout=10s --start-period=20s --retries=3 \
    CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=8)"]

CMD ["shadowgt", "api", "--host", "0.0.0.0", "--port", "8000"]
