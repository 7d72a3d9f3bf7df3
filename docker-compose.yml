# The service over a read-only store volume, and (profile "train") a training
# job writing new versions into the same store. Published ports are in
# docker-compose.override.yml, which a plain `docker compose up` loads.
services:
  service:
    build:
      context: .
      dockerfile: docker/service.Dockerfile
    environment:
      GNET_STORE: /models
      GNET_ADMIN_TOKEN: ${GNET_ADMIN_TOKEN:-}
    volumes:
      - ${GNET_STORE_DIR:-./store}:/models:ro
    healthcheck:
      test: ["CMD-SHELL", "python -c \"import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=2)\""]
      interval: 10s
      timeout: 3s
      retries: 3
      start_period: 20s
    restart: unless-stopped

  train:
    profiles: ["train"]
    build:
      context: .
      dockerfile: docker/train.Dockerfile
    environment:
      GNET_STORE: /models
      GNET_DATA_DIR: /data
    volumes:
      - ${GNET_STORE_DIR:-./store}:/models
      - ${GNET_DATA_DIR:-../shared/datasets}:/data:ro
