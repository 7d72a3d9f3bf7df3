# The scale-out stack's published ports, on loopback (docker-compose.scale.yml says why
# they live here): the S3 endpoint for `gnet train --publish`, and haproxy.
services:
  seaweedfs:
    ports: ["127.0.0.1:8333:8333"]
  haproxy:
    ports: ["127.0.0.1:8080:8080"]
