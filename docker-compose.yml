# docker compose up --build --scale worker=4
# Redis holds the queue and job state; every api and worker container mounts the same
# shadowgt-data volume at /data (SHADOWGT_DATA_DIR), where masks, images and job records live.
name: shadowgt

services:
  redis:
    image: redis:7
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redis-data:/data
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
      - "8000:8000"
    environment:
      REDIS_URL: redis://redis:6379/0
      SHADOWGT_DATA_DIR: /data
    volumes:
      - shadowgt-data:/data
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
    # POV-Ray renders in /dev/shm when it is writable; Docker's default 64 MB is too small for
    # several batches of 16-bit PPM frames at once.
    shm_size: "1gb"
    # The image's HEALTHCHECK probes the API's HTTP port, which a worker does not serve.
    healthcheck:
      disable: true
    depends_on:
      redis:
        condition: service_healthy
    restart: unless-stopped

volumes:
  redis-data:
  shadowgt-data:
