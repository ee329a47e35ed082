"""The deployment files, validated as far as this machine allows (no Docker engine, no
Kubernetes API server): compose with docker-compose's own parser, the manifests against the
Kubernetes schemas, the Dockerfiles against the tree they copy from."""
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
K8S = ROOT / "deploy" / "k8s"
VALIDATE = Path(sys.executable).parent / "kubernetes-validate"


@pytest.mark.skipif(not shutil.which("docker-compose"), reason="docker-compose is installed by scripts/setup.sh")
def test_compose_file_is_valid_and_safe_by_default():
    r = subprocess.run(["docker-compose", "-f", str(ROOT / "docker-compose.yml"), "config"],
                       capture_output=True, text=True, cwd=ROOT, env={"PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stderr
    config = yaml.safe_load(r.stdout)
    services = config["services"]
    assert set(services) == {"coordinator", "worker", "gateway"}
    for name, s in services.items():
        assert "healthcheck" in s and s["restart"] == "unless-stopped", name
        assert s["deploy"]["resources"]["limits"], name
    # Only the gateway is published, and on loopback unless BIND says otherwise.
    assert "ports" not in services["coordinator"] and "ports" not in services["worker"]
    assert services["gateway"]["ports"][0].startswith("127.0.0.1:8000:") or \
        services["gateway"]["ports"][0].get("host_ip") == "127.0.0.1"


@pytest.mark.skipif(not VALIDATE.exists(), reason="kubernetes-validate is in requirements.txt")
def test_kubernetes_manifests_pass_the_schemas(tmp_path):
    kustomization = yaml.safe_load((K8S / "kustomization.yaml").read_text())
    listed = set(kustomization["resources"])
    assert listed == {p.name for p in K8S.glob("*.yaml")} - {"kustomization.yaml"}
    files = [str(K8S / f) for f in sorted(listed)]
    r = subprocess.run([str(VALIDATE), "--strict", *files], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    # The validator does fail: a worker count that is not a number.
    bad = tmp_path / "workers.yaml"
    bad.write_text((K8S / "workers.yaml").read_text().replace("replicas: 4", 'replicas: "four"'))
    assert subprocess.run([str(VALIDATE), "--strict", str(bad)], capture_output=True).returncode != 0
    # Probes are wired to the gateway's real health endpoints.
    gateway = next(d for d in yaml.safe_load_all((K8S / "gateway.yaml").read_text()) if d["kind"] == "Deployment")
    container = gateway["spec"]["template"]["spec"]["containers"][0]
    assert container["readinessProbe"]["httpGet"]["path"] == "/readyz"
    assert container["livenessProbe"]["httpGet"]["path"] == "/healthz"


@pytest.mark.parametrize("name", ["cluster.Dockerfile", "gateway.Dockerfile"])
def test_dockerfiles_are_portable_multistage_and_non_root(name):
    text = (ROOT / "deploy" / name).read_text()
    assert len(re.findall(r"^FROM ", text, re.M)) >= 2
    assert "-march=native" not in text and "RENDASUNDER_NATIVE=OFF" in text
    assert re.search(r"^USER rendasunder$", text, re.M)
    # Everything they copy from the build context exists.
    for line in re.findall(r"^COPY (?!--from)(.+)$", text, re.M):
        for src in line.split()[:-1]:
            assert (ROOT / src).exists(), f"{name}: COPY {src} is not in the tree"
