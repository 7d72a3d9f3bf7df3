# Training as a batch job: torch (CPU) and PyTorch Geometric; writes new versions
# into the store volume. Build from the repository root:
#   docker build -f docker/train.Dockerfile .
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY pyproject.toml README.md ./
COPY scene_graph scene_graph
COPY model_store model_store
COPY service service
COPY training training
COPY gnet_cli gnet_cli
RUN python -m venv /opt/venv \
    && /opt/venv/bin/pip install --upgrade pip \
    && /opt/venv/bin/pip install ".[train]"
RUN useradd --create-home --uid 10001 gnet
USER gnet
ENV PATH=/opt/venv/bin:$PATH \
    GNET_STORE=/models \
    GNET_DATA_DIR=/data \
    PYTHONUNBUFFERED=1
ENTRYPOINT ["gnet", "train"]
CMD ["--dataset", "maniac", "--out", "/tmp/run", "--publish", "maniac"]
