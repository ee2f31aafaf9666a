# imutwin on one Docker host: the service, a Dask scheduler and two Dask workers, all from the
# repository's Dockerfile (the image holds sim_core and the `campaign` extra, so the workers can
# run campaign tasks). What runs where and which settings matter: docs/scaling.md.
#
#   printf 'rig-3:%s\n' "$(printf %s "$KEY" | sha256sum | cut -d' ' -f1)" > deploy/keys.txt
#   chmod 644 deploy/keys.txt          # digests only; the service runs as uid 10001
#   docker compose -f deploy/compose.yaml up --build -d
#   curl -H "Authorization: Bearer $KEY" http://127.0.0.1:8000/v1/presets
#
# Every container runs as the image's non-root user (10001) on a read-only root filesystem with
# every capability dropped; what must be writable is a tmpfs (/tmp) or a named volume:
#   numba-cache  numba's compiled kernels (NUMBA_CACHE_DIR in the Dockerfile); a new volume starts
#                as a copy of the image's folder, compiled at build time, so nothing compiles at start
#   campaigns    campaign datasets (IMUTWIN_CAMPAIGN_DIR): the service and the workers see the same
#                files; on several hosts use shared storage or an object-store URL (docs/scaling.md)
# The Dask ports (8786 scheduler, 8787/8788 health) are not published: Dask's protocol runs any code
# its clients send, so only this project's network may reach them.
name: imutwin

x-image: &image
  build:
    context: ..
    dockerfile: Dockerfile
  image: imutwin:local

x-hardening: &hardening
  user: "10001:10001"
  read_only: true
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]
  tmpfs:
    - /tmp:size=512m
  restart: unless-stopped

services:
  imutwin:
    <<: [*image, *hardening]
    environment:
      IMUTWIN_WORKERS: "2"                        # service worker processes (docs/scaling.md)
      IMUTWIN_DASK_SCHEDULER: tcp://scheduler:8786
      IMUTWIN_CAMPAIGN_DIR: /var/lib/imutwin/campaigns
      IMUTWIN_API_KEYS_FILE: /run/secrets/imutwin_api_keys
      IMUTWIN_SHUTDOWN_GRACE_S: "10"              # stop_grace_period below must exceed it (+5 s margin)
    secrets:
      - imutwin_api_keys
    ports:
      - "8000:8000"
    volumes:
      - numba-cache:/var/cache/imutwin-numba
      - campaigns:/var/lib/imutwin/campaigns
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=2)"]
      interval: 10s
      timeout: 3s
      start_period: 20s
      retries: 3
    stop_grace_period: 30s
    depends_on:
      scheduler:
        condition: service_healthy
    deploy:
      resources:
        limits:
          cpus: "2"
          memory: 4g

  scheduler:
    <<: [*image, *hardening]
    command: ["dask", "scheduler", "--port", "8786", "--dashboard-address", ":8787"]
    volumes:
      - numba-cache:/var/cache/imutwin-numba       # sim_core's kernels import only with a writable cache
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8787/health', timeout=2)"]
      interval: 10s
      timeout: 3s
      start_period: 10s
      retries: 3
    deploy:
      resources:
        limits:
          cpus: "1"
          memory: 1g

  worker:
    <<: [*image, *hardening]
    # one single-threaded worker process per container (the Nanny restarts it if it dies); the
    # memory limit is the container's (auto); spill files go to the tmpfs
    command: ["dask", "worker", "tcp://scheduler:8786", "--nworkers", "1", "--nthreads", "1",
              "--memory-limit", "auto", "--local-directory", "/tmp/dask", "--dashboard-address", ":8788"]
    volumes:
      - numba-cache:/var/cache/imutwin-numba
      - campaigns:/var/lib/imutwin/campaigns
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8788/health', timeout=2)"]
      interval: 10s
      timeout: 3s
      start_period: 20s
      retries: 3
    depends_on:
      scheduler:
        condition: service_healthy
    deploy:
      replicas: 2
      resources:
        limits:
          cpus: "1"
          memory: 2g

secrets:
  imutwin_api_keys:
    file: ./keys.txt                              # SHA-256 digests of the keys (README, "Deployment")

volumes:
  numba-cache:
  campaigns:
