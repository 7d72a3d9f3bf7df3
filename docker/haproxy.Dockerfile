# haproxy for the compose scale-out stack (docker-compose.scale.yml): Debian's,
# built from the service image's base, so no registry image is needed. It reads
# its configuration where the upstream haproxy image does and runs the same way
# (master-worker, foreground, as user haproxy), so either image takes the same
# compose file (HAPROXY_IMAGE=haproxy:2.6).
#   docker build -f docker/haproxy.Dockerfile -t gnet-haproxy .
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}
# Debian's haproxy of the base's release: its security updates, not a pinned point release.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends haproxy \
    && rm -rf /var/lib/apt/lists/* \
    && mkdir -p /usr/local/etc/haproxy
# the package's own system user (as the upstream image's): its uid is the package's choice
# hadolint ignore=DL3066
USER haproxy
EXPOSE 8080
STOPSIGNAL SIGUSR1
CMD ["haproxy", "-W", "-db", "-f", "/usr/local/etc/haproxy/haproxy.cfg"]
