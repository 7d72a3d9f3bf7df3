# The two commands of the README: `make run` and `make test`. Both build the
# virtual environment from scratch when it is missing or pyproject.toml changed.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
GNET := $(VENV)/bin/gnet
GNET_STORE ?= store
export GNET_STORE

.PHONY: install run test test-docker test-browser lint typecheck unit clean proto \
	test-packages browser-packages

# The Debian packages the tests run for real, installed (as root, with apt-get) only
# when missing; without root or apt-get, one line names them within seconds.
# COMMAND:PACKAGE where the two differ (scripts/ensure-debian-packages).
TEST_PACKAGES := haproxy nginx
BROWSER_PACKAGES := chromium chromedriver:chromium-driver
BENCH_PACKAGES := wrk
ENSURE := sh scripts/ensure-debian-packages

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch is pinned (==2.13.0, the CPU build) in the train extra
	$(PY) -m pip install --quiet -e ".[train,serve,dev,client]"
	touch $@

install: $(VENV)/.installed

# Train and publish a MANIAC model when the store holds none (the segments model: the
# event chain that lets go of finished actions beside a segment chain, in compact
# forests, its answer decoded into segments: steadier on continuous streams and right on
# more single demos than the stream model before it, and 8 MB, so four versions share
# the default memory budget, results/cv-streams; MAKE_RUN_MODEL=stream or chain for the
# others), write every
# MANIAC demo as an example for the /demo page, then serve the store on
# 127.0.0.1:8000 (GNET_HOST / GNET_PORT to change) with the keyframe images.
DEMO_EXAMPLES ?= runs/demo-examples
MAKE_RUN_MODEL ?= segments
DATA_DIR ?= $(or $(GNET_DATA_DIR),../shared/datasets)
run: install
	@if [ -n "$$(ls -A "$(GNET_STORE)/maniac/versions" 2>/dev/null)" ]; then \
		echo "store $(GNET_STORE) already holds a MANIAC model:"; \
		$(GNET) store list maniac; \
	else \
		$(GNET) train --dataset maniac --model $(MAKE_RUN_MODEL) --out runs/maniac --publish maniac --alias production; \
	fi
	@[ -n "$$(ls -A "$(DEMO_EXAMPLES)" 2>/dev/null)" ] || \
		$(GNET) export-demo --all --out "$(DEMO_EXAMPLES)" --data-dir "$(DATA_DIR)"
	@ls "$(DEMO_EXAMPLES)"/stream-*.json >/dev/null 2>&1 || \
		$(GNET) export-demo --streams 2 --out "$(DEMO_EXAMPLES)" --data-dir "$(DATA_DIR)"
	@echo "the demo page: http://$${GNET_HOST:-127.0.0.1}:$${GNET_PORT:-8000}/demo"
	GNET_DEMO_EXAMPLES="$(DEMO_EXAMPLES)" \
	GNET_DEMO_IMAGES="$$([ -d "$(DATA_DIR)/maniac_keyframes" ] && echo "$(DATA_DIR)/maniac_keyframes")" \
	$(GNET) serve

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	# the layering and no-cycle contracts of pyproject.toml ([tool.importlinter])
	$(VENV)/bin/lint-imports --no-cache
	$(VENV)/bin/hadolint docker/service.Dockerfile docker/train.Dockerfile \
		docker/seaweedfs.Dockerfile docker/haproxy.Dockerfile

typecheck: install
	$(VENV)/bin/mypy

unit: install
	$(PY) -m pytest

test-packages:
	@$(ENSURE) $(TEST_PACKAGES)

browser-packages:
	@$(ENSURE) $(BROWSER_PACKAGES)

# The packages first: a machine without them stops before the venv is built.
test: test-packages lint typecheck unit

# The /demo page in Debian's headless chromium (selenium + chromedriver) against
# a real `gnet serve` (tests/test_browser.py); screenshots go to tests/artifacts/.
test-browser: browser-packages install
	$(PY) -m pytest -m browser -v tests/test_browser.py

# The second test command (CI runs both): build the service image with the
# private daemon of ../shared/tools/docker-local, run it against a store that
# `gnet train` publishes, and bring the compose stack up (tests/test_docker_service.py);
# then the scale-out stack: SeaweedFS, haproxy and three replicas, promoted, a replica
# killed and the store stopped under load (tests/test_docker_scale.py).
test-docker: install
	$(PY) -m pytest -m docker -v -s tests/test_docker_service.py tests/test_docker_scale.py

# Regenerate the v2 gRPC protobuf code (committed) from service/grpc/grpc_predict_v2.proto,
# loaded into a private descriptor pool: tritonclient's copy of the same names sits in the
# default one, and two copies there clash in one process (kserve#3099).
proto: install
	cd service/grpc && ../../$(PY) -m grpc_tools.protoc -I. --python_out=. --pyi_out=. grpc_predict_v2.proto
	sed -i 's/_descriptor_pool.Default().AddSerializedFile(/_descriptor_pool.DescriptorPool().AddSerializedFile(/' service/grpc/grpc_predict_v2_pb2.py

clean:
	rm -rf $(VENV) .mypy_cache .pytest_cache .ruff_cache

# Benchmarks (benchmarks/README.md): each script prints a table and saves JSON
# under benchmarks/results/. wrk is Debian's (installed as root when missing); the
# bench extra adds py-spy. Run nothing else meanwhile: the machine has 2 cores.
.PHONY: bench soak bench-peers

$(VENV)/.bench-installed: $(VENV)/.installed
	$(PY) -m pip install --quiet -e ".[bench]"
	touch $@

bench: $(VENV)/.bench-installed
	@$(ENSURE) $(BENCH_PACKAGES)
	$(PY) -m benchmarks.model_path
	$(PY) -m benchmarks.scatter_export
	$(PY) -m benchmarks.http_load
	$(PY) -m benchmarks.profile_server
	$(PY) -m benchmarks.profile_server --name profile-before --before c86a85b
	$(PY) -m benchmarks.speedup
	$(PY) -m benchmarks.ort_chunk
	$(PY) -m benchmarks.footprint
	$(PY) -m benchmarks.training_time
	$(PY) -m benchmarks.sequences
	$(MAKE) bench-request-path
	$(PY) -m benchmarks.report

# Issue 30's figures: the request path with the windowed GNet and with the model
# `make run` publishes (MAKE_RUN_MODEL, trained into its own store when missing).
BENCH_RUN_STORE ?= $(CURDIR)/benchmarks/.work/store-$(MAKE_RUN_MODEL)
.PHONY: bench-request-path
bench-request-path: $(VENV)/.bench-installed
	@$(ENSURE) $(BENCH_PACKAGES)
	@[ -n "$$(ls -A "$(BENCH_RUN_STORE)/maniac/versions" 2>/dev/null)" ] || \
		$(GNET) train --dataset maniac --model $(MAKE_RUN_MODEL) --no-progress \
			--out benchmarks/.work/run-$(MAKE_RUN_MODEL) \
			--publish maniac --alias production --store "$(BENCH_RUN_STORE)"
	$(PY) -m benchmarks.profile_server --name profile-gnet
	$(PY) -m benchmarks.profile_server --store "$(BENCH_RUN_STORE)" --name profile-$(MAKE_RUN_MODEL)
	$(PY) -m benchmarks.noisy_neighbour --name noisy-gnet
	$(PY) -m benchmarks.noisy_neighbour --store "$(BENCH_RUN_STORE)" --name noisy-$(MAKE_RUN_MODEL)
	$(PY) -m benchmarks.refused_work --store "$(BENCH_RUN_STORE)" \
		--name refused_work-$(MAKE_RUN_MODEL)
	$(PY) -m benchmarks.sequences --store "$(BENCH_RUN_STORE)" --rounds 2 \
		--name sequences-$(MAKE_RUN_MODEL)

# The same ONNX model under MLServer and KServe (each in its own venv under
# benchmarks/.peers-venv, made on first use and kept), side by side with this service.
bench-peers: $(VENV)/.bench-installed
	@$(ENSURE) $(BENCH_PACKAGES)
	@command -v taskset >/dev/null || { echo "taskset is missing (util-linux)"; exit 1; }
	$(PY) -m benchmarks.peers

# Ten minutes at concurrency 16: memory growth and errors (benchmarks/soak.py).
soak: $(VENV)/.bench-installed
	@$(ENSURE) $(BENCH_PACKAGES)
	$(PY) -m benchmarks.soak
	$(PY) -m benchmarks.report
