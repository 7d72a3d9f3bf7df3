# The inference service: serving dependencies only (no torch, no PyTorch Geometric).
# Build from the repository root:  docker build -f docker/service.Dockerfile .
ARG BASE_IMAGE=python:3.11-slim

FROM ${BASE_IMAGE} AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY pyproject.toml README.md ./
COPY scene_graph scene_graph
COPY model_store model_store
COPY service service
COPY training/__init__.py training/paths.py training/recipe.py training/commands.py training/
COPY gnet_cli gnet_cli
RUN python -m venv /opt/venv \
    && /opt/venv/bin/pip install --upgrade pip \
    && /opt/venv/bin/pip install ".[serve]"

FROM ${BASE_IMAGE}
COPY --from=build /opt/venv /opt/venv
RUN useradd --create-home --uid 10001 gnet
USER gnet
ENV PATH=/opt/venv/bin:$PATH \
    GNET_STORE=/models \
    GNET_HOST=0.0.0.0 \
    GNET_PORT=8000 \
    PYTHONUNBUFFERED=1
EXPOSE 8000
HEALTHCHECK --interval=10s --timeout=3s --start-period=20s --retries=3 \
    CMD python -c "import os, urllib.request; urllib.request.urlopen(f'http://127.0.0.1:{os.environ[\"GNET_PORT\"]}/readyz', timeout=2)"
ENTRYPOINT ["gnet", "serve"]
