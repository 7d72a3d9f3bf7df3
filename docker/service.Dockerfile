# The inference service: serving dependencies only (no torch, no PyTorch
# Geometric, not even the training package). Build from the repository root:
#   docker build -f docker/service.Dockerfile -t gnet-service .
# Configured only through GNET_* environment variables (service/README.md).
ARG BASE_IMAGE=python:3.11-slim

FROM ${BASE_IMAGE} AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
# Debian's strip for the pruning below; this stage is thrown away, the image has none of it.
# hadolint ignore=DL3008
RUN apt-get update && apt-get install -y --no-install-recommends binutils \
    && rm -rf /var/lib/apt/lists/*
RUN python -m venv /opt/venv
# Dependencies first, from pyproject.toml alone, so a source change does not
# reinstall them.
COPY pyproject.toml README.md ./
COPY docker/requirements.py docker/
RUN /opt/venv/bin/python docker/requirements.py serve > requirements.txt \
    && /opt/venv/bin/pip install --requirement requirements.txt
COPY scene_graph scene_graph
COPY model_store model_store
COPY service service
COPY gnet_cli gnet_cli
# The wheel is built without dependencies (they are in already) and without
# the training package, which is not copied in. What serving never imports is
# pruned (about 75 MB): botocore's API models of every AWS service but S3 and
# the credential services, onnxruntime's offline tools (quantization,
# transformer fusion), numpy's own test suite, and the debugging symbols of
# uvloop's, cryptography's and grpc's extensions (15 MB; numpy's bundled
# OpenBLAS is left alone: stripped, it no longer loads); the container tests
# create an S3 client and serve every test window without them.
RUN /opt/venv/bin/pip install --no-deps . \
    && site=$(/opt/venv/bin/python -c "import sysconfig; print(sysconfig.get_path('purelib'))") \
    && find "$site/botocore/data" -mindepth 1 -maxdepth 1 -type d \
        ! -name s3 ! -name sts ! -name sso ! -name sso-oidc -exec rm -rf {} + \
    && rm -rf "$site/onnxruntime/transformers" "$site/onnxruntime/quantization" \
        "$site/onnxruntime/tools" \
    && find "$site/numpy" -depth -type d -name tests -exec rm -rf {} + \
    && strip --strip-unneeded "$site"/uvloop/*.so "$site"/cryptography/hazmat/bindings/*.so \
    && find "$site/grpc" -name "*.so" -exec strip --strip-unneeded {} + \
    && find /opt/venv -depth -name __pycache__ -type d -exec rm -rf {} + \
    && /opt/venv/bin/pip uninstall --yes --quiet setuptools pip \
    && /opt/venv/bin/python -m compileall -q /opt/venv/lib

FROM ${BASE_IMAGE}
COPY --from=build /opt/venv /opt/venv
RUN useradd --system --no-create-home --uid 10001 gnet
USER 10001
ENV PATH=/opt/venv/bin:$PATH \
    GNET_STORE=/models \
    GNET_HOST=0.0.0.0 \
    GNET_PORT=8000 \
    GNET_GRPC_PORT=8001 \
    ORT_DISABLE_TELEMETRY=1 \
    PYTHONUNBUFFERED=1
VOLUME ["/models"]
EXPOSE 8000 8001
HEALTHCHECK --interval=5s --timeout=3s --start-period=30s --retries=3 \
    CMD ["python", "-m", "service.healthcheck"]
ENTRYPOINT ["gnet", "serve"]
