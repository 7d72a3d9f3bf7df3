"""The deployment files: Kubernetes manifests against the Kubernetes JSON schemas, haproxy's
configuration checked by haproxy itself, and the compose file's topology.

The schemas are the ones ``kubernetes-validate`` ships (nothing is downloaded).
KServe's ``InferenceService`` is a custom resource with no schema there: its
predictor's containers, volumes and security context are validated as the
core ``Pod`` fields they are, and its own fields are checked by name.
"""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

import kubernetes_validate  # type: ignore[import-untyped]
import pytest
import yaml  # type: ignore[import-untyped]

from gnet_testing.haproxy import haproxy_binary, render_module

REPO = Path(__file__).resolve().parents[1]
K8S = REPO / "deploy" / "k8s"
KUBERNETES = "1.37.0"
CORE = {
    "deployment.yaml": "Deployment",
    "service.yaml": "Service",
    "pdb.yaml": "PodDisruptionBudget",
    "hpa.yaml": "HorizontalPodAutoscaler",
}


def load(name: str) -> dict[str, Any]:
    document: dict[str, Any] = yaml.safe_load((K8S / name).read_text())
    return document


@pytest.mark.parametrize(("name", "kind"), sorted(CORE.items()))
def test_manifest_matches_the_kubernetes_schema(name: str, kind: str) -> None:
    document = load(name)
    assert document["kind"] == kind
    kubernetes_validate.validate(document, KUBERNETES, strict=True)


def test_a_broken_manifest_is_refused() -> None:
    document = load("deployment.yaml")
    document["spec"]["replicas"] = "three"
    with pytest.raises(kubernetes_validate.ValidationError, match="three"):
        kubernetes_validate.validate(document, KUBERNETES, strict=True)


def test_deployment_probes_and_the_images_security_settings() -> None:
    pod = load("deployment.yaml")["spec"]["template"]["spec"]
    (container,) = pod["containers"]
    assert container["readinessProbe"]["httpGet"]["path"] == "/readyz"
    assert container["livenessProbe"]["httpGet"]["path"] == "/healthz"
    dockerfile = (REPO / "docker" / "service.Dockerfile").read_text()
    assert f"USER {pod['securityContext']['runAsUser']}" in dockerfile  # the image's user
    assert pod["securityContext"]["runAsNonRoot"] is True
    assert container["securityContext"]["readOnlyRootFilesystem"] is True
    env = {e["name"]: e.get("value") for e in container["env"]}
    assert env["GNET_STORE"].startswith("s3://") and env["GNET_CACHE_DIR"] == "/cache"
    cache = next(v for v in pod["volumes"] if v["name"] == "cache")["emptyDir"]["sizeLimit"]
    assert cache.endswith("Gi") and float(env["GNET_CACHE_MAX_MB"]) * 1e6 < int(cache[:-2]) * 2**30
    mounts = {m["mountPath"] for m in container["volumeMounts"]}
    assert {"/cache", "/tmp"} <= mounts  # the only writable places
    selector = load("service.yaml")["spec"]["selector"]
    assert selector == load("deployment.yaml")["spec"]["selector"]["matchLabels"]
    assert load("pdb.yaml")["spec"]["selector"]["matchLabels"] == selector
    assert load("hpa.yaml")["spec"]["scaleTargetRef"]["name"] == "gnet"


def test_inference_service_is_a_custom_v2_predictor_of_the_image() -> None:
    isvc = load("inferenceservice.yaml")
    assert (isvc["apiVersion"], isvc["kind"]) == ("serving.kserve.io/v1beta1", "InferenceService")
    predictor = isvc["spec"]["predictor"]
    assert set(predictor) <= {
        "minReplicas", "maxReplicas", "securityContext", "containers", "volumes"
    }  # fmt: skip
    (container,) = predictor["containers"]
    assert container["name"] == "kserve-container"
    assert (
        container["image"]
        == load("deployment.yaml")["spec"]["template"]["spec"]["containers"][0]["image"]
    )
    assert container["readinessProbe"]["httpGet"]["path"] == "/v2/health/ready"
    pod = {
        "apiVersion": "v1",
        "kind": "Pod",
        "metadata": {"name": "gnet-predictor"},
        "spec": {k: predictor[k] for k in ("securityContext", "containers", "volumes")},
    }
    kubernetes_validate.validate(pod, KUBERNETES, strict=True)


def test_haproxy_configuration_is_valid_and_the_compose_one_is_rendered(tmp_path: Path) -> None:
    render = render_module().render
    compose = render(":8080", ["gnet-1:8000", "gnet-2:8000", "gnet-3:8000"])
    assert (REPO / "deploy" / "haproxy" / "haproxy.cfg").read_text() == compose
    config = tmp_path / "haproxy.cfg"
    config.write_text(render("127.0.0.1:18080", ["127.0.0.1:1", "127.0.0.1:2"]))
    checked = subprocess.run(
        [haproxy_binary(), "-c", "-f", str(config)], capture_output=True, text=True
    )
    assert checked.returncode == 0, checked.stdout + checked.stderr
    for text in ("option httpchk GET /v2/health/ready", "hash-type consistent", "retry-on "):
        assert text in compose
    broken = tmp_path / "broken.cfg"
    broken.write_text(compose.replace("balance leastconn", "balance nonsense"))
    assert (
        subprocess.run([haproxy_binary(), "-c", "-f", str(broken)], capture_output=True).returncode
        != 0
    )


def test_compose_scale_topology() -> None:
    compose = yaml.safe_load((REPO / "docker-compose.scale.yml").read_text())
    services = compose["services"]
    assert {"seaweedfs", "haproxy", "gnet-1", "gnet-2", "gnet-3"} <= set(services)
    cfg = (REPO / "deploy" / "haproxy" / "haproxy.cfg").read_text()
    for name in ("gnet-1", "gnet-2", "gnet-3"):
        replica = services[name]
        assert replica["read_only"] is True and "/cache" in replica["tmpfs"]
        assert replica["environment"]["GNET_STORE"].startswith("s3://")
        assert replica["environment"]["AWS_ENDPOINT_URL"] == "http://seaweedfs:8333"
        assert f"server {name} {name}:8000 check" in cfg
    assert "-master.telemetry=false" in services["seaweedfs"]["command"]
    keys = {services[name]["environment"]["GNET_SEQUENCE_KEY"] for name in ("gnet-1", "gnet-2")}
    assert len(keys) == 1 and all(keys)  # one key for all: a token resumes on any replica
    # built here, from the service image's base: no registry image is needed
    for name, dockerfile in (("seaweedfs", "seaweedfs"), ("haproxy", "haproxy")):
        build = services[name]["build"]
        assert build["dockerfile"] == f"docker/{dockerfile}.Dockerfile"
        assert build["args"]["BASE_IMAGE"] == "${BASE_IMAGE:-python:3.11-slim}"
        assert services[name]["image"].startswith(f"${{{dockerfile.upper()}_IMAGE:-gnet-")
    # published ports live in their own file, so a host-network daemon (CI) can leave them out
    assert not any("ports" in service for service in services.values())
    ports = yaml.safe_load((REPO / "docker-compose.scale.ports.yml").read_text())["services"]
    assert ports["haproxy"]["ports"] == ["127.0.0.1:8080:8080"]
