# CI: the private daemon of ../shared/tools/docker-local has no bridge network,
# so the service shares the host's network and binds loopback only. Passed
# with -f after docker-compose.yml, so the override's ports are not loaded.
services:
  service:
    network_mode: host
    build:
      network: host
    environment:
      GNET_HOST: 127.0.0.1
      GNET_PORT: ${GNET_PORT:-8000}
      GNET_GRPC_PORT: ${GNET_GRPC_PORT:-0}
