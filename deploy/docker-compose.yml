# stirl on one Docker host: the server and N rollout workers.
#
#   cp deploy/.env.example deploy/.env      # then fill in both tokens (openssl rand -hex 32)
#   docker compose -f deploy/docker-compose.yml up -d --build --scale worker=4
#   STIRL_CLIENT_TOKEN=... target/debug/stirl submit examples/sac/inverted_pendulum.toml --watch
#
# docs/deploy.md has the details. tests/test_deploy.py runs these same commands and
# environments as local processes, reading them from this file.
name: stirl

services:
  server:
    build:
      context: ..
      dockerfile: deploy/Dockerfile.server
      args:
        STIRL_TORCH_FULL: ${STIRL_TORCH_FULL:-0}
    image: ${STIRL_IMAGE_PREFIX:-}stirl-server:${STIRL_TAG:-0.1.0}
    environment:
      STIRL_LISTEN: 0.0.0.0:50051
      STIRL_METRICS_LISTEN: 0.0.0.0:9464
      STIRL_DATA_DIR: /data
      STIRL_CLIENT_TOKEN: ${STIRL_CLIENT_TOKEN:?set STIRL_CLIENT_TOKEN in deploy/.env (openssl rand -hex 32)}
      STIRL_WORKER_TOKEN: ${STIRL_WORKER_TOKEN:?set STIRL_WORKER_TOKEN in deploy/.env (openssl rand -hex 32)}
    volumes:
      - stirl-data:/data
    ports:
      # Loopback by default: without TLS the tokens cross the network in clear text.
      # Set STIRL_PUBLISH_ADDR=0.0.0.0 for workers on other machines (docs/deploy.md).
      - "${STIRL_PUBLISH_ADDR:-127.0.0.1}:${STIRL_PORT:-50051}:50051"
      - "${STIRL_PUBLISH_ADDR:-127.0.0.1}:${STIRL_METRICS_PORT:-9464}:9464"
    healthcheck:
      # gRPC health (grpc.health.v1), which needs no token.
      test: ["CMD", "python3", "/opt/stirl/healthcheck.py"]
      interval: 10s
      timeout: 5s
      start_period: 30s
      retries: 3
    # Running jobs checkpoint on SIGTERM within STIRL_SHUTDOWN_DEADLINE_S (10 s).
    stop_grace_period: 30s
    restart: unless-stopped

  worker:
    build:
      context: ..
      dockerfile: deploy/Dockerfile.worker
    image: ${STIRL_IMAGE_PREFIX:-}stirl-worker:${STIRL_TAG:-0.1.0}
    environment:
      STIRL_SERVER: server:50051
      STIRL_WORKER_TOKEN: ${STIRL_WORKER_TOKEN:?set STIRL_WORKER_TOKEN in deploy/.env (openssl rand -hex 32)}
    depends_on:
      server:
        condition: service_healthy
    # No container_name, so `--scale worker=N` works; each worker serves every job.
    stop_grace_period: 10s
    restart: unless-stopped

volumes:
  stirl-data:
