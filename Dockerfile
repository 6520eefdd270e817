# shadowgt: the API (default command) and the render worker (`shadowgt worker`) share this image.
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# POV-Ray 3.7 from Debian's packages (the scenes use no include files, so no recommends).
RUN apt-get update \
    && apt-get install -y --no-install-recommends povray \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /src
COPY . /src
RUN pip install . && rm -rf /src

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
