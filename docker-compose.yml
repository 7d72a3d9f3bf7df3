# The service over a read-only store volume and, behind the "train" profile, a
# training job publishing new versions into the same store:
#   docker compose up -d                                  # serve ./store
#   docker compose --profile train run --rm train         # train + publish a version
# Paths: GNET_STORE_DIR (default ./store), GNET_DATA_DIR (default ../shared/datasets).
# Published ports live in docker-compose.override.yml, which a plain `up` loads;
# CI uses docker-compose.ci.yml instead (host network, see docker/README.md).
services:
  service:
    build:
      context: .
      dockerfile: docker/service.Dockerfile
      args:
        BASE_IMAGE: ${BASE_IMAGE:-python:3.11-slim}
    image: gnet-service:${GNET_IMAGE_TAG:-latest}
    environment:
      GNET_STORE: /models
      GNET_ADMIN_TOKEN: ${GNET_ADMIN_TOKEN:-}
      GNET_RELOAD_INTERVAL_S: ${GNET_RELOAD_INTERVAL_S:-1}
      GNET_LOG_LEVEL: ${GNET_LOG_LEVEL:-info}
    volumes:
      - ${GNET_STORE_DIR:-./store}:/models:ro
    # Nothing in the image is written at run time (bytecode is compiled in).
    read_only: true
    tmpfs: [/tmp]
    healthcheck:
      test: ["CMD-SHELL", "python -m service.healthcheck"]
      interval: 5s
      timeout: 3s
      retries: 3
      start_period: 30s
    restart: unless-stopped

  train:
    profiles: ["train"]
    build:
      context: .
      dockerfile: docker/train.Dockerfile
      args:
        BASE_IMAGE: ${BASE_IMAGE:-python:3.11-slim}
    image: gnet-train:${GNET_IMAGE_TAG:-latest}
    user: "${GNET_UID:-10001}:${GNET_GID:-10001}"
    environment:
      GNET_STORE: /models
      GNET_DATA_DIR: /data
    volumes:
      - ${GNET_STORE_DIR:-./store}:/models
      - ${GNET_DATA_DIR:-../shared/datasets}:/data:ro
