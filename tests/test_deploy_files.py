"""deploy/: every Kubernetes manifest validates offline against the Kubernetes schemas
(kubernetes-validate, strict), the compose file against the Compose Specification's schema
(vendored in deploy/schema/), and both are checked against the code they deploy so that they
cannot drift silently: setting names and values, probe paths, the port, the shutdown grace,
the non-root user, the writable folders, the Dask address and the shared campaign folder.
No Docker daemon or cluster here: the files are read as data."""

from __future__ import annotations

import base64
import hashlib
import json
import re
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import jsonschema
import kubernetes_validate
import pytest
import yaml
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import ENV_PREFIX, Settings
from service.ws.server import HARD_EXIT_MARGIN_S
from tests.test_service_deploy import _dockerfile

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy"
K8S = DEPLOY / "k8s"
COMPOSE = DEPLOY / "compose.yaml"
COMPOSE_SCHEMA = DEPLOY / "schema" / "compose-spec.json"

# The oldest Kubernetes minor the manifests target (the preStop `sleep` action is on by default
# from 1.30; 1.32 is the oldest minor cloud providers still support at the time of writing) and
# the newest kubernetes-validate 1.37 bundles: the manifests must be valid for both.
K8S_VERSIONS = ("1.32", "1.37")

KNOWN_SETTINGS = frozenset(ENV_PREFIX + name.upper() for name in Settings.model_fields)
IMUTWIN_IMAGE = "imutwin"  # the image name the manifests use (kustomization.yaml `images` rewrites it)


# -- reading the files ---------------------------------------------------------------------------

def _manifest_files() -> list[Path]:
    return sorted(p for p in K8S.glob("*.yaml") if p.name != "kustomization.yaml")


def _docs(path: Path) -> list[dict[str, Any]]:
    return [d for d in yaml.safe_load_all(path.read_text(encoding="utf-8")) if d is not None]


def _objects() -> list[dict[str, Any]]:
    return [d for p in _manifest_files() for d in _docs(p)]


def _kustomization() -> dict[str, Any]:
    return yaml.safe_load((K8S / "kustomization.yaml").read_text(encoding="utf-8"))


def _compose() -> dict[str, Any]:
    return yaml.safe_load(COMPOSE.read_text(encoding="utf-8"))


def _one(kind: str, name: str) -> dict[str, Any]:
    found = [o for o in _objects() if o["kind"] == kind and o["metadata"]["name"] == name]
    assert len(found) == 1, f"expected one {kind} {name} in deploy/k8s, found {len(found)}"
    return found[0]


def _deployments() -> list[dict[str, Any]]:
    return [o for o in _objects() if o["kind"] == "Deployment"]


def _containers(pod: dict[str, Any]) -> Iterator[dict[str, Any]]:
    yield from pod.get("initContainers", [])
    yield from pod["containers"]


def _main(deployment: dict[str, Any]) -> dict[str, Any]:
    (container,) = deployment["spec"]["template"]["spec"]["containers"]
    return container


def _mounts(deployment: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """mountPath -> the volume mounted there, for the main container."""
    volumes = {v["name"]: v for v in deployment["spec"]["template"]["spec"].get("volumes", [])}
    return {m["mountPath"]: volumes[m["name"]] for m in _main(deployment).get("volumeMounts", [])}


def _dockerfile_env() -> dict[str, str]:
    env: dict[str, str] = {}
    for word, rest in _dockerfile():
        if word == "ENV":
            env.update(m.groups() for m in re.finditer(r"(\w+)=(\S+)", rest))
    return env


def _image_uid_gid() -> tuple[int, int]:
    """The uid and gid the image runs as: its last USER, which must be the numeric user its
    useradd created (a name cannot be checked by Kubernetes' runAsNonRoot)."""
    ins = _dockerfile()
    user = [r for w, r in ins if w == "USER"][-1]
    m = re.fullmatch(r"(\d+):(\d+)", user)
    assert m, f"the Dockerfile's USER {user!r} is not numeric uid:gid"
    useradd = next(r for w, r in ins if w == "RUN" and "useradd" in r)
    created = re.search(r"useradd .*--uid (\d+)", useradd)
    assert created and created[1] == m[1]
    return int(m[1]), int(m[2])


def _k8s_settings() -> dict[str, str]:
    """IMUTWIN_* the service pods get: the settings ConfigMap and the container's own env."""
    env = dict(_one("ConfigMap", "imutwin-settings")["data"])
    env.update({e["name"]: e["value"] for e in _main(_one("Deployment", "imutwin")).get("env", [])
                if "value" in e})
    return env


def _compose_settings() -> dict[str, str]:
    return {k: str(v) for k, v in _compose()["services"]["imutwin"]["environment"].items()}


def _settings(env: dict[str, str]) -> Settings:
    """The Settings these variables make (a bad value fails here, naming the setting)."""
    fields = {k.removeprefix(ENV_PREFIX).lower(): v for k, v in env.items()
              if k.startswith(ENV_PREFIX)}
    return Settings(**fields)


def _duration_s(text: str) -> float:
    """A compose duration ('30s', '1m30s', '500ms') in seconds."""
    units = {"h": 3600.0, "m": 60.0, "s": 1.0, "ms": 1e-3, "us": 1e-6}
    parts = re.findall(r"(\d+(?:\.\d+)?)(ms|us|h|m|s)", text)
    assert parts and "".join(n + u for n, u in parts) == text, f"not a compose duration: {text!r}"
    return sum(float(n) * units[u] for n, u in parts)


# -- the files are valid -------------------------------------------------------------------------

@pytest.mark.parametrize("version", K8S_VERSIONS)
@pytest.mark.parametrize("path", _manifest_files(), ids=lambda p: p.name)
def test_every_manifest_validates_strictly_against_the_kubernetes_schemas(path, version):
    docs = _docs(path)
    assert docs, f"{path.name} holds no object"
    for doc in docs:
        assert kubernetes_validate.validate(doc, version, strict=True) == version


def test_strict_validation_fails_on_an_unknown_field_and_a_wrong_type():
    """The validator does catch what a typo makes (so the test above can fail)."""
    deployment = _one("Deployment", "imutwin")
    typo = json.loads(json.dumps(deployment))
    _main(typo)["readinesProbe"] = _main(typo).pop("readinessProbe")
    with pytest.raises(kubernetes_validate.ValidationError, match="readinesProbe"):
        kubernetes_validate.validate(typo, K8S_VERSIONS[-1], strict=True)
    wrong = json.loads(json.dumps(deployment))
    _main(wrong)["ports"][0]["containerPort"] = "8000"
    with pytest.raises(kubernetes_validate.ValidationError):
        kubernetes_validate.validate(wrong, K8S_VERSIONS[-1], strict=True)


def test_the_kustomization_lists_every_manifest_and_generates_the_keys_secret():
    kust = _kustomization()
    assert kust["apiVersion"] == "kustomize.config.k8s.io/v1beta1" and kust["kind"] == "Kustomization"
    assert set(kust) <= {"apiVersion", "kind", "labels", "resources", "secretGenerator", "images"}
    examples = {p.name for p in _manifest_files() if p.name.endswith(".example.yaml")}
    assert sorted(kust["resources"]) == sorted(p.name for p in _manifest_files() if p.name not in examples)
    # the API keys come from a file the operator writes (no placeholder key is ever applied)
    (generated,) = kust["secretGenerator"]
    assert generated["files"] == ["keys.txt"] and "keys.txt" in (DEPLOY / ".gitignore").read_text().split()
    example = next(o for p in examples for o in _docs(K8S / p) if o["kind"] == "Secret")
    assert example["metadata"]["name"] == generated["name"] and set(example["stringData"]) == {"keys.txt"}
    mounted = [v["secret"]["secretName"] for d in _deployments()
               for v in d["spec"]["template"]["spec"].get("volumes", []) if "secret" in v]
    assert mounted == [generated["name"]]
    (image,) = kust["images"]
    assert image["name"] == IMUTWIN_IMAGE
    for d in _deployments():
        for c in _containers(d["spec"]["template"]["spec"]):
            assert c["image"] == IMUTWIN_IMAGE, f"{d['metadata']['name']}/{c['name']}: {c['image']}"


@pytest.mark.skipif(shutil.which("kubectl") is None, reason="needs kubectl (its built-in kustomize)")
def test_kustomize_renders_objects_that_validate_and_refuses_without_a_keys_file(tmp_path):
    """What `kubectl apply -k` would send: the generated Secret and the rewritten names and images
    validate too; without keys.txt nothing renders (no deployment without keys)."""
    shutil.copytree(K8S, tmp_path / "k8s")

    def render() -> subprocess.CompletedProcess[str]:
        return subprocess.run(["kubectl", "kustomize", str(tmp_path / "k8s")], capture_output=True,
                              text=True, timeout=120)

    refused = render()
    assert refused.returncode != 0 and "keys.txt" in refused.stderr
    digest = hashlib.sha256(b"a-test-key-of-at-least-16-chars").hexdigest()
    (tmp_path / "k8s" / "keys.txt").write_text(f"rig-3:{digest}\n")
    rendered = render()
    assert rendered.returncode == 0, rendered.stderr
    objects = [d for d in yaml.safe_load_all(rendered.stdout) if d]
    assert len(objects) == len(_kustomization()["resources"]) + 1  # + the generated Secret
    for doc in objects:
        kubernetes_validate.validate(doc, K8S_VERSIONS[-1], strict=True)
    (secret,) = [o for o in objects if o["kind"] == "Secret"]
    assert digest in base64.b64decode(secret["data"]["keys.txt"]).decode()
    (deployment,) = [o for o in objects if o["kind"] == "Deployment" and o["metadata"]["name"] == "imutwin"]
    volumes = deployment["spec"]["template"]["spec"]["volumes"]
    assert secret["metadata"]["name"] in [v["secret"]["secretName"] for v in volumes if "secret" in v]


def _compose_validator() -> jsonschema.Draft7Validator:
    schema = json.loads(COMPOSE_SCHEMA.read_text(encoding="utf-8"))
    assert schema["title"] == "Compose Specification" and "draft-07" in schema["$schema"]
    return jsonschema.Draft7Validator(schema)


def test_the_compose_file_validates_against_the_compose_specification():
    errors = sorted(_compose_validator().iter_errors(_compose()), key=lambda e: list(e.absolute_path))
    assert not errors, "\n".join(f"{'/'.join(map(str, e.absolute_path))}: {e.message}" for e in errors)
    assert {"imutwin", "scheduler", "worker"} <= set(_compose()["services"])


def test_the_compose_schema_fails_on_an_unknown_key():
    broken = _compose()
    broken["services"]["worker"]["replica"] = 2
    assert any("replica" in e.message for e in _compose_validator().iter_errors(broken))


# -- cross-checks against the code ---------------------------------------------------------------

def _deploy_texts() -> dict[str, str]:
    files = [ROOT / "Dockerfile", COMPOSE, ROOT / "docs" / "scaling.md", *sorted(K8S.glob("*.yaml"))]
    return {str(p.relative_to(ROOT)): p.read_text(encoding="utf-8") for p in files}


def test_every_imutwin_variable_named_in_deploy_files_is_a_setting():
    """Variables, comments and docs alike: a name that is no setting is a typo the service would
    only warn about at startup (service.settings.unknown_env_settings)."""
    named = {(where, m) for where, text in _deploy_texts().items()
             for m in re.findall(r"\bIMUTWIN_[A-Z0-9_]*[A-Z0-9]\b", text)}
    assert {m for _, m in named} >= {"IMUTWIN_API_KEYS_FILE", "IMUTWIN_SHUTDOWN_GRACE_S"}
    unknown = sorted((where, m) for where, m in named
                     if m not in KNOWN_SETTINGS)
    assert not unknown, f"not a Settings field: {unknown}"


def test_the_settings_the_deploy_files_set_are_valid_values():
    for env in (_k8s_settings(), _compose_settings()):
        assert set(env) <= KNOWN_SETTINGS
        _settings(env)  # a pydantic ValidationError names the bad one
        assert env.get("IMUTWIN_WORKERS", "1").isdigit() and int(env.get("IMUTWIN_WORKERS", "1")) >= 1


def test_probe_and_healthcheck_paths_answer_200_from_the_app():
    """Each path a probe or healthcheck asks for is answered 200 by the app once started (and a
    path the app lacks is not, so a renamed route fails here)."""
    service = _main(_one("Deployment", "imutwin"))
    assert service["livenessProbe"]["httpGet"]["path"] == "/healthz"
    assert service["readinessProbe"]["httpGet"]["path"] == "/readyz"
    paths = {service[p]["httpGet"]["path"] for p in ("livenessProbe", "readinessProbe", "startupProbe")}
    url = re.search(r"http://[^'\" ]+", " ".join(_compose()["services"]["imutwin"]["healthcheck"]["test"]))
    assert url is not None
    paths.add(urlsplit(url[0]).path)
    with TestClient(create_app(Settings())) as client:
        for path in sorted(paths):
            assert client.get(path).status_code == 200, path
        assert client.get("/health").status_code == 404


def test_the_container_port_is_the_services_port_everywhere():
    port = Settings().port
    env = _dockerfile_env()
    assert int(env["IMUTWIN_PORT"]) == port and "IMUTWIN_PORT" not in _k8s_settings()
    assert [r for w, r in _dockerfile() if w == "EXPOSE"] == [str(port)]
    deployment = _one("Deployment", "imutwin")
    (cport,) = _main(deployment)["ports"]
    assert cport["containerPort"] == port
    for probe in ("livenessProbe", "readinessProbe", "startupProbe"):
        assert _main(deployment)[probe]["httpGet"]["port"] == cport["name"]
    (sport,) = _one("Service", "imutwin")["spec"]["ports"]
    assert sport["targetPort"] in (cport["name"], port)
    compose = _compose()["services"]["imutwin"]
    assert [p.rsplit(":", 1)[1] for p in compose["ports"]] == [str(port)]
    assert f"127.0.0.1:{port}/" in " ".join(compose["healthcheck"]["test"])


def test_the_termination_grace_outlasts_the_shutdown_grace():
    """Kubernetes and compose kill the container after their grace period; the service needs its
    own (IMUTWIN_SHUTDOWN_GRACE_S) plus the margin after which it exits by itself
    (service.ws.server.HARD_EXIT_MARGIN_S), after the preStop hook."""
    k8s_grace = _settings(_k8s_settings()).shutdown_grace_s
    pod = _one("Deployment", "imutwin")["spec"]["template"]["spec"]
    pre_stop = _main(_one("Deployment", "imutwin"))["lifecycle"]["preStop"]["sleep"]["seconds"]
    assert pod["terminationGracePeriodSeconds"] > pre_stop + k8s_grace + HARD_EXIT_MARGIN_S
    compose = _compose()["services"]["imutwin"]
    compose_grace = _settings(_compose_settings()).shutdown_grace_s
    assert _duration_s(compose["stop_grace_period"]) > compose_grace + HARD_EXIT_MARGIN_S


def test_every_container_runs_as_the_images_non_root_user_on_a_read_only_root():
    uid, gid = _image_uid_gid()
    assert uid != 0 and gid != 0
    for d in _deployments():
        pod = d["spec"]["template"]["spec"]
        ctx = pod["securityContext"]
        name = d["metadata"]["name"]
        assert (ctx["runAsNonRoot"], ctx["runAsUser"], ctx["runAsGroup"]) == (True, uid, gid), name
        assert ctx["seccompProfile"]["type"] == "RuntimeDefault", name
        assert pod["automountServiceAccountToken"] is False, name
        for c in _containers(pod):
            sc = c["securityContext"]
            assert sc["allowPrivilegeEscalation"] is False and sc["readOnlyRootFilesystem"] is True, name
            assert sc["capabilities"]["drop"] == ["ALL"] and "add" not in sc["capabilities"], name
            assert "resources" in c and "requests" in c["resources"] and "memory" in c["resources"]["limits"]
    for name, svc in _compose()["services"].items():
        assert svc["user"] == f"{uid}:{gid}" and svc["read_only"] is True, name
        assert svc["cap_drop"] == ["ALL"] and "no-new-privileges:true" in svc["security_opt"], name


def test_what_must_be_writable_is_a_volume():
    """A read-only root: /tmp is an emptyDir or tmpfs, and numba's cache (NUMBA_CACHE_DIR in the
    Dockerfile: sim_core's kernels do not even import without a writable one) is a volume that the
    pods which compute fill from the image first (compiled at build time)."""
    cache = _dockerfile_env()["NUMBA_CACHE_DIR"]
    for d in _deployments():
        pod = d["spec"]["template"]["spec"]
        mounts = _mounts(d)
        name = d["metadata"]["name"]
        assert "emptyDir" in mounts["/tmp"] and "emptyDir" in mounts[cache], name
        if name == "dask-scheduler":
            continue  # runs no kernel: an empty cache will do
        (init,) = pod["initContainers"]
        seed = init["volumeMounts"][0]
        assert seed["name"] == next(m["name"] for m in _main(d)["volumeMounts"] if m["mountPath"] == cache)
        assert f"cp -a {cache}/. {seed['mountPath']}/" in " ".join(init["command"]), name
    for name, svc in _compose()["services"].items():
        assert any(t.split(":")[0] == "/tmp" for t in svc["tmpfs"]), name
        assert any(v.split(":")[1] == cache for v in svc["volumes"]), name


def _scheduler_port(command: list[str]) -> int:
    assert command[:2] == ["dask", "scheduler"]
    return int(command[command.index("--port") + 1])


def test_the_service_and_the_workers_point_at_the_scheduler():
    compose = _compose()["services"]
    address = urlsplit(_compose_settings()["IMUTWIN_DASK_SCHEDULER"])
    assert address.scheme == "tcp" and address.hostname in compose
    assert address.port == _scheduler_port(compose[address.hostname]["command"])
    assert compose["worker"]["command"][:3] == ["dask", "worker", address.geturl()]
    assert compose["worker"]["deploy"]["replicas"] == 2

    address = urlsplit(_k8s_settings()["IMUTWIN_DASK_SCHEDULER"])
    service = _one("Service", address.hostname)
    scheduler = _one("Deployment", "dask-scheduler")
    assert service["spec"]["selector"].items() <= scheduler["spec"]["template"]["metadata"]["labels"].items()
    (port,) = [p for p in service["spec"]["ports"] if p["port"] == address.port]
    (cport,) = [p for p in _main(scheduler)["ports"] if p["name"] == port["targetPort"]]
    assert cport["containerPort"] == _scheduler_port(_main(scheduler)["command"])
    assert _main(_one("Deployment", "dask-worker"))["command"][:3] == ["dask", "worker", address.geturl()]


def test_the_campaign_folder_is_one_shared_volume_for_the_service_and_the_workers():
    folder = _dockerfile_env()["IMUTWIN_CAMPAIGN_DIR"]
    assert _compose_settings()["IMUTWIN_CAMPAIGN_DIR"] == folder == _k8s_settings()["IMUTWIN_CAMPAIGN_DIR"]
    claims = {_mounts(_one("Deployment", n))[folder]["persistentVolumeClaim"]["claimName"]
              for n in ("imutwin", "dask-worker")}
    (claim,) = claims
    assert "ReadWriteMany" in _one("PersistentVolumeClaim", claim)["spec"]["accessModes"]
    compose = _compose()["services"]
    volumes = {v.split(":")[0] for n in ("imutwin", "worker") for v in compose[n]["volumes"]
               if v.split(":")[1] == folder}
    (volume,) = volumes
    assert volume in _compose()["volumes"]


def test_the_api_keys_come_from_a_mounted_file():
    keys = Path(_k8s_settings()["IMUTWIN_API_KEYS_FILE"])
    mounted = _mounts(_one("Deployment", "imutwin"))[str(keys.parent)]
    assert keys.name == "keys.txt" and mounted["secret"]["secretName"] == "imutwin-api-keys"
    assert "IMUTWIN_API_KEYS" not in _k8s_settings() and "IMUTWIN_API_KEYS" not in _compose_settings()
    compose = _compose()
    path = Path(_compose_settings()["IMUTWIN_API_KEYS_FILE"])
    assert path.parent == Path("/run/secrets") and path.name in compose["services"]["imutwin"]["secrets"]
    assert compose["secrets"][path.name]["file"] == "./keys.txt"


def test_the_service_objects_select_the_service_pods():
    deployment = _one("Deployment", "imutwin")
    labels = deployment["spec"]["template"]["metadata"]["labels"]
    assert deployment["spec"]["selector"]["matchLabels"].items() <= labels.items()
    assert _one("Service", "imutwin")["spec"]["selector"].items() <= labels.items()
    assert _one("PodDisruptionBudget", "imutwin")["spec"]["selector"]["matchLabels"].items() <= labels.items()
    target = _one("HorizontalPodAutoscaler", "imutwin")["spec"]["scaleTargetRef"]
    assert (target["kind"], target["name"]) == ("Deployment", "imutwin")
    assert "replicas" not in deployment["spec"]  # the autoscaler owns it
    # CPU utilisation is measured against the request, so the request must be there
    assert "cpu" in _main(deployment)["resources"]["requests"]
