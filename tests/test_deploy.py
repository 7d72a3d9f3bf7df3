"""The deployment files: Kubernetes manifests against the Kubernetes JSON schemas, haproxy's
configuration checked by haproxy itself, and the compose file's topology.

The schemas are the ones ``kubernetes-validate`` ships (nothing is downloaded).
KServe's ``InferenceService`` is a custom resource with no schema there: its
predictor's containers, volumes and security context are validated as the
core ``Pod`` fields they are, and its own fields are checked by name.
"""

from __future__ import annotations

import json
import shutil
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
    "networkpolicy.yaml": "NetworkPolicy",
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
        "minReplicas", "maxReplicas", "securityContext", "containers", "volumes",
        "automountServiceAccountToken",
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
        "spec": {
            k: predictor[k]
            for k in ("securityContext", "containers", "volumes", "automountServiceAccountToken")
        },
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
    # one key file for all: a token resumes on any replica
    assert {str(services[n]["env_file"]) for n in ("gnet-1", "gnet-2", "gnet-3")} == {
        str(["deploy/sequence.env"])
    }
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


def _pods() -> dict[str, dict[str, Any]]:
    """The pod specs that serve: the Deployment's and the InferenceService's predictor."""
    return {
        "deployment.yaml": load("deployment.yaml")["spec"]["template"]["spec"],
        "inferenceservice.yaml": load("inferenceservice.yaml")["spec"]["predictor"],
    }


@pytest.mark.parametrize("name", ["deployment.yaml", "inferenceservice.yaml"])
def test_serving_pods_share_the_sequence_key_and_are_hardened(name: str) -> None:
    """Issue 18: GNET_SEQUENCE_KEY from a Secret (one key list for every replica), no
    service-account token, ephemeral storage bounded, a read-only store identity."""
    pod = _pods()[name]
    assert pod["automountServiceAccountToken"] is False
    (container,) = pod["containers"]
    env = {e["name"]: e for e in container["env"]}
    key = env["GNET_SEQUENCE_KEY"]
    assert "value" not in key and key["valueFrom"]["secretKeyRef"]["name"] == "gnet-sequence"
    assert not key["valueFrom"]["secretKeyRef"].get("optional", False)
    for aws in ("AWS_ACCESS_KEY_ID", "AWS_SECRET_ACCESS_KEY"):
        assert env[aws]["valueFrom"]["secretKeyRef"]["name"] == "gnet-s3-readonly"
    # Issue 27: callers are told apart by key behind KServe's queue proxy too, and the keys
    # come from a Secret the pod cannot start without (never "optional": no keys, no pod).
    assert env["GNET_API_KEYS_FILE"]["value"] == "/etc/gnet/keys.json"
    mounts = {m["name"]: m for m in container["volumeMounts"]}
    assert mounts["api-keys"]["mountPath"] == "/etc/gnet" and mounts["api-keys"]["readOnly"]
    volumes = {v["name"]: v for v in pod["volumes"]}
    secret = volumes["api-keys"]["secret"]
    assert secret["secretName"] == "gnet-api-keys" and not secret.get("optional", False)
    resources = container["resources"]
    for kind in ("requests", "limits"):
        assert "ephemeral-storage" in resources[kind]
    assert resources["limits"]["memory"] == "1Gi"  # what service/README.md sizes the limits for


def test_the_network_policy_selects_the_serving_pods() -> None:
    policy = load("networkpolicy.yaml")
    pods = load("deployment.yaml")["spec"]["template"]["metadata"]["labels"]
    assert policy["spec"]["podSelector"]["matchLabels"].items() <= pods.items()
    assert set(policy["spec"]["policyTypes"]) == {"Ingress", "Egress"}
    ports = {p["port"] for rule in policy["spec"]["ingress"] for p in rule["ports"]}
    assert ports == {8000, 8001}
    out = {p["port"] for rule in policy["spec"]["egress"] for p in rule["ports"]}
    assert out == {8333, 53}  # the object store and DNS, nothing else


def test_compose_replicas_read_the_sequence_key_from_an_env_file() -> None:
    services = yaml.safe_load((REPO / "docker-compose.scale.yml").read_text())["services"]
    for name in ("gnet-1", "gnet-2", "gnet-3"):
        replica = services[name]
        assert "GNET_SEQUENCE_KEY" not in replica["environment"]
        # the short form: docker-compose 1.29 (the CI daemon's) reads no other; a missing
        # file stops compose, as required: true would
        assert replica["env_file"] == ["deploy/sequence.env"]
        # and callers by API key: behind haproxy every client has its address (issue 27)
        assert replica["environment"]["GNET_API_KEYS_FILE"] == "/etc/gnet/keys.json"
        assert replica["volumes"] == ["./deploy/api-keys.json:/etc/gnet/keys.json:ro"]
    assert "deploy/api-keys.json" in (REPO / ".gitignore").read_text().splitlines()
    identities = json.loads((REPO / "deploy" / "seaweedfs" / "s3.json").read_text())
    by_key = {c["accessKey"]: i for i in identities["identities"] for c in i["credentials"]}
    for name in ("gnet-1", "gnet-2", "gnet-3"):  # serving reads with a read-only identity
        key = services[name]["environment"]["AWS_ACCESS_KEY_ID"].split(":-")[1].rstrip("}")
        assert set(by_key[key]["actions"]) == {"Read", "List"}
    example = (REPO / "deploy" / "sequence.env.example").read_text()
    (line,) = [ln for ln in example.splitlines() if ln.startswith("GNET_SEQUENCE_KEY=")]
    assert len(line.split("=", 1)[1].encode()) >= 32  # the service refuses a shorter key
    assert "deploy/sequence.env" in (REPO / ".gitignore").read_text().splitlines()


def test_haproxy_pins_v2_sequence_steps_never_retries_them_and_keeps_websockets() -> None:
    config = render_module().render(":8080", ["a:1", "b:2"])
    defaults = config.split("defaults", 1)[1].split("frontend", 1)[0]
    assert "timeout tunnel 1h" in defaults
    frontend = config.split("frontend gnet", 1)[1].split("backend", 1)[0]
    assert "req.body,json_query('$.parameters.sequence_id')" in frontend
    assert "/infer$" in frontend and "http-buffer-request" in defaults
    sequences = config.split("backend gnet_sequences", 1)[1]
    retry_rules = [ln.strip() for ln in sequences.splitlines() if "disable-l7-retry" in ln]
    assert any("/v1/models/" in r for r in retry_rules)
    assert any("/v2/models/" in r and "/infer$" in r for r in retry_rules)


def test_nginx_configuration_is_valid_and_pins_v2_sequence_steps(tmp_path: Path) -> None:
    """``nginx -t`` on the configuration (replicas pointed at 127.0.0.1 so that it resolves),
    included in a minimal http block, as the file's header says to use it."""
    text = (REPO / "deploy" / "nginx" / "gnet.conf").read_text()
    v2 = text.split("location ~ ^/v2/models/", 1)[1].split("}", 1)[0]
    assert "proxy_pass http://$gnet_v2_upstream;" in v2
    retries = [
        ln.strip() for ln in v2.splitlines() if ln.strip().startswith("proxy_next_upstream ")
    ]
    assert retries == ["proxy_next_upstream error timeout;"]  # no non_idempotent: never replayed
    assert "hash $gnet_v2_sequence consistent;" in text
    nginx = shutil.which("nginx") or "/usr/sbin/nginx"
    assert Path(nginx).exists(), "nginx is needed to check deploy/nginx/gnet.conf"
    (tmp_path / "gnet.conf").write_text(text.replace("gnet-1:8000", "127.0.0.1:1")
                                        .replace("gnet-2:8000", "127.0.0.1:2")
                                        .replace("gnet-3:8000", "127.0.0.1:3"))  # fmt: skip
    temp = " ".join(f"{kind}_temp_path {tmp_path / kind};" for kind in
                    ("client_body", "proxy", "fastcgi", "uwsgi", "scgi"))  # fmt: skip
    (tmp_path / "nginx.conf").write_text(
        f"pid {tmp_path / 'nginx.pid'};\nerror_log stderr;\nevents {{}}\n"
        f"http {{ access_log off; {temp} include {tmp_path / 'gnet.conf'}; }}\n"
    )
    checked = subprocess.run(
        [nginx, "-t", "-p", str(tmp_path), "-c", str(tmp_path / "nginx.conf"), "-e", "stderr"],
        capture_output=True,
        text=True,
    )
    assert checked.returncode == 0, checked.stderr
    broken = tmp_path / "gnet.conf"
    broken.write_text(broken.read_text().replace("hash $gnet_v2_sequence", "hash_nonsense $x"))
    again = subprocess.run(
        [nginx, "-t", "-p", str(tmp_path), "-c", str(tmp_path / "nginx.conf"), "-e", "stderr"],
        capture_output=True,
    )
    assert again.returncode != 0
