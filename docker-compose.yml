# docker compose up --build --scale worker=4
# Redis holds the queue and job state; every api and worker container mounts the same
# shadowgt-data volume at /data (SHADOWGT_DATA_DIR), where masks, images and job records live.
# Without Docker: scripts/compose_podman.py runs this file with plain podman commands
# (scripts/containers-test.sh builds the image offline and runs it).
name: shadowgt

services:
  redis:
    image: redis:7
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redis-data:/data
    networks: [backend]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  api:
    build: .
    command: ["shadowgt", "api", "--host", "0.0.0.0", "--port", "8000"]
    ports:
      - "${SHADOWGT_API_PORT:-8000}:8000"
    environment:
      REDIS_URL: redis://redis:6379/0
      SHADOWGT_DATA_DIR: /data
    volumes:
      - shadowgt-data:/data
    # backend reaches Redis; frontend carries the published port.
    networks: [backend, frontend]
    # Only /data (the volume) and /tmp are written; everything else stays as built.
    read_only: true
    tmpfs: [/tmp]
    cap_drop: [ALL]
    security_opt: ["no-new-privileges:true"]
    depends_on:
      redis:
        condition: service_healthy
    restart: unless-stopped

  worker:
    build: .
    command: ["shadowgt", "worker"]
    environment:
      REDIS_URL: redis://redis:6379/0
      SHADOWGT_DATA_DIR: /data
    volumes:
      - shadowgt-data:/data
    # backend is internal: a worker reaches Redis and nothing else, no internet.
    networks: [backend]
    read_only: true
    tmpfs: [/tmp]
    # POV-Ray renders in /dev/shm when it is writable; Docker's default 64 MB is too small for
    # several batches of 16-bit PPM frames at once.
    shm_size: "1gb"
    # POV-Ray runs under bubblewrap (SHADOWGT_SANDBOX=bwrap, the default): as this non-root user
    # bwrap makes a user namespace (no capability needed, so ALL are dropped) and mounts a fresh
    # /proc for its PID namespace, which the kernel refuses while the engine masks parts of the
    # container's /proc (/proc/kcore, /proc/sys read-only, ...): systempaths=unconfined lifts
    # only that mask (podman's unmask=ALL), nothing else. no-new-privileges: bwrap is not setuid.
    # Docker's default seccomp profile also blocks unshare(CLONE_NEWUSER) without CAP_SYS_ADMIN
    # (moby/moby#42441); under Docker add "seccomp=unconfined" here (podman's profile allows it).
    cap_drop: [ALL]
    security_opt: ["systempaths=unconfined", "no-new-privileges:true"]
    # The image's HEALTHCHECK probes the API's HTTP port, which a worker does not serve.
    healthcheck:
      disable: true
    depends_on:
      redis:
        condition: service_healthy
    restart: unless-stopped

networks:
  backend:
    internal: true
  frontend: {}

volumes:
  redis-data:
  shadowgt-data:
