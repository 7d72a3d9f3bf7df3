# Training as a batch job: torch (CPU build) and PyTorch Geometric; publishes
# new versions into the store volume, reads the datasets from a read-only one.
# Build from the repository root:
#   docker build -f docker/train.Dockerfile -t gnet-train .
# PyPI's Linux torch wheel is the CUDA build (several GB), so torch comes from
# the CPU index first; TORCH_INDEX_URL points elsewhere (a mirror) if needed.
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}
ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
RUN python -m venv /opt/venv
COPY pyproject.toml README.md ./
COPY docker/requirements.py docker/
# The requirements are read from pyproject.toml, so its pins (torch==2.13.0)
# are the ones installed; dependencies before sources, for the layer cache.
RUN /opt/venv/bin/python docker/requirements.py train > requirements.txt \
    && /opt/venv/bin/pip install --index-url "${TORCH_INDEX_URL}" "$(grep '^torch==' requirements.txt)" \
    && /opt/venv/bin/pip install --requirement requirements.txt
COPY scene_graph scene_graph
COPY model_store model_store
COPY training training
COPY service service
COPY gnet_cli gnet_cli
RUN /opt/venv/bin/pip install --no-deps . \
    && rm -rf /src/build
# Runs as whichever user owns the store on the host (compose: GNET_UID/GNET_GID);
# 10001 by default, never root. HOME in /tmp, as an arbitrary uid has no home.
USER 10001:10001
ENV PATH=/opt/venv/bin:$PATH \
    HOME=/tmp \
    GNET_STORE=/models \
    GNET_DATA_DIR=/data \
    PYTHONUNBUFFERED=1
WORKDIR /tmp
ENTRYPOINT ["gnet", "train"]
CMD ["--dataset", "maniac", "--out", "/tmp/run", "--no-progress", "--publish", "maniac"]
