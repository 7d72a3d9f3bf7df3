# CI (tests/test_docker_scale.py): the private daemon of ../shared/tools/docker-local has
# no bridge network, so every container shares the host's network, binds 127.0.0.1 only,
# and takes the free ports the test chose (GNET_SCALE_*); names such as `seaweedfs` do not
# resolve there, so the replicas reach the store and haproxy the replicas on 127.0.0.1,
# through a haproxy.cfg the test renders with deploy/haproxy/render.py. Everything else
# (images, cache, read-only root, the shared sequence key, restarts) is the scale file's.
x-ci-replica: &ci-replica
  network_mode: host
  build:
    network: host

services:
  seaweedfs:
    network_mode: host
    build:
      network: host
    command: >-
      mini -dir=/data -ip=127.0.0.1 -ip.bind=127.0.0.1 -master.telemetry=false
      -admin.ui=false -webdav=false -s3.config=/etc/seaweedfs/s3.json -bucket=gnet
      -master.port=${GNET_SCALE_WEED_0} -master.port.grpc=${GNET_SCALE_WEED_1}
      -volume.port=${GNET_SCALE_WEED_2} -volume.port.grpc=${GNET_SCALE_WEED_3}
      -filer.port=${GNET_SCALE_WEED_4} -filer.port.grpc=${GNET_SCALE_WEED_5}
      -s3.port=${GNET_SCALE_S3_PORT} -s3.port.grpc=${GNET_SCALE_WEED_7}
      -admin.port=${GNET_SCALE_WEED_8} -admin.port.grpc=${GNET_SCALE_WEED_9}
      -s3.port.iceberg=0 -s3.port.lance=0 -volume.max=0

  gnet-1:
    <<: *ci-replica
    environment:
      AWS_ENDPOINT_URL: http://127.0.0.1:${GNET_SCALE_S3_PORT}
      GNET_HOST: 127.0.0.1
      GNET_PORT: ${GNET_SCALE_PORT_1}
      GNET_GRPC_PORT: 0
  gnet-2:
    <<: *ci-replica
    environment:
      AWS_ENDPOINT_URL: http://127.0.0.1:${GNET_SCALE_S3_PORT}
      GNET_HOST: 127.0.0.1
      GNET_PORT: ${GNET_SCALE_PORT_2}
      GNET_GRPC_PORT: 0
  gnet-3:
    <<: *ci-replica
    environment:
      AWS_ENDPOINT_URL: http://127.0.0.1:${GNET_SCALE_S3_PORT}
      GNET_HOST: 127.0.0.1
      GNET_PORT: ${GNET_SCALE_PORT_3}
      GNET_GRPC_PORT: 0

  haproxy:
    network_mode: host
    build:
      network: host
    volumes:
      - ${GNET_SCALE_HAPROXY_CFG}:/usr/local/etc/haproxy/haproxy.cfg:ro
