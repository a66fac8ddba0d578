"""Reads the deploy files the way Docker, Compose and Kubernetes do, and checks that
they agree with each other and with the rest of the repository.

- a library for tests/test_deploy.py: `image(dockerfile)` (the final stage's ENV,
  ENTRYPOINT, CMD, HEALTHCHECK, COPY and EXPOSE), `interpolate` (Compose's `${VAR}`
  forms), `read_env_file` and `container` (the command and environment Compose gives
  a service's container);
- `python deploy/deploy_files.py COMPOSE_JSON`, run by deploy/validate.sh with the
  output of `docker-compose config --format json`: the cross-references that no
  schema sees (names, ports, tokens, image tags, the torch pins of scripts/setup.sh).
  Exits 1 and names each problem.
"""

from __future__ import annotations

import json
import re
import shlex
import sys
from dataclasses import dataclass, field
from pathlib import Path

DEPLOY = Path(__file__).resolve().parent
ROOT = DEPLOY.parent
COMPOSE_FILE = DEPLOY / "docker-compose.yml"
K8S = DEPLOY / "k8s"


@dataclass
class Image:
    """What the final stage of a Dockerfile sets for its containers."""

    env: dict[str, str] = field(default_factory=dict)
    entrypoint: list[str] = field(default_factory=list)
    cmd: list[str] = field(default_factory=list)
    healthcheck: list[str] = field(default_factory=list)  # the exec form after CMD
    copies: dict[str, str] = field(default_factory=dict)  # container path -> context path
    expose: list[int] = field(default_factory=list)
    args: dict[str, str] = field(default_factory=dict)  # ARG defaults, every stage


def _instructions(text: str) -> list[tuple[str, str]]:
    out, current = [], ""
    for line in text.splitlines():
        if line.lstrip().startswith("#"):
            continue  # comments, also between continuation lines
        if line.rstrip().endswith("\\"):
            current += line.rstrip()[:-1] + " "
            continue
        current += line
        if current.strip():
            word, _, rest = current.strip().partition(" ")
            out.append((word.upper(), rest.strip()))
        current = ""
    return out


def _exec_form(instruction: str, value: str) -> list[str]:
    try:
        parsed = json.loads(value)
    except json.JSONDecodeError:
        parsed = None
    if not (isinstance(parsed, list) and all(isinstance(a, str) for a in parsed)):
        # The shell form runs under /bin/sh -c, which does not pass SIGTERM on.
        raise ValueError(f"{instruction} must use the exec (JSON array) form, got: {value}")
    return parsed


def image(dockerfile: Path) -> Image:
    img = Image()
    for word, rest in _instructions(dockerfile.read_text()):
        if word == "FROM":
            img = Image(args=img.args)  # only the final stage's settings reach the container
        elif word == "ARG":
            name, _, default = rest.partition("=")
            img.args[name] = default
        elif word == "ENV":
            tokens = shlex.split(rest)
            if tokens and "=" not in tokens[0]:  # legacy `ENV KEY value`
                img.env[tokens[0]] = " ".join(tokens[1:])
            else:
                img.env.update(t.split("=", 1) for t in tokens)
        elif word in ("ENTRYPOINT", "CMD"):
            setattr(img, word.lower(), _exec_form(word, rest))
        elif word == "HEALTHCHECK":
            options = rest.split(" CMD ", 1)
            if len(options) != 2:
                raise ValueError(f"HEALTHCHECK must run a command: {rest}")
            img.healthcheck = _exec_form("HEALTHCHECK CMD", options[1].strip())
        elif word == "COPY":
            parts = shlex.split(rest)
            if any(p.startswith("--from") for p in parts):
                continue  # from a build stage, not the context
            *sources, dest = [p for p in parts if not p.startswith("--")]
            for src in sources:
                target = dest + Path(src).name if dest.endswith("/") else dest
                img.copies[target] = src
        elif word == "EXPOSE":
            img.expose += [int(p.split("/")[0]) for p in rest.split()]
    return img


_VAR = re.compile(r"\$(?:(\$)|\{([A-Za-z_][A-Za-z0-9_]*)(?:(:?[-?])([^}]*))?\}|([A-Za-z_][A-Za-z0-9_]*))")


def interpolate(value, env: dict[str, str]):
    """Compose's interpolation of `$$`, `$VAR`, `${VAR}`, `${VAR:-default}`, `${VAR-default}`,
    `${VAR:?error}` and `${VAR?error}`, applied to every string in `value`."""
    if isinstance(value, dict):
        return {k: interpolate(v, env) for k, v in value.items()}
    if isinstance(value, list):
        return [interpolate(v, env) for v in value]
    if not isinstance(value, str):
        return value

    def one(m: re.Match) -> str:
        if m.group(1):
            return "$"
        name = m.group(2) or m.group(5)
        op, arg = m.group(3), m.group(4)
        present = name in env
        unset = not present or (op is not None and op.startswith(":") and env[name] == "")
        if op and op.endswith("-"):
            return arg if unset else env[name]
        if op and op.endswith("?"):
            if unset:
                raise KeyError(f"{name}: {arg}")
            return env[name]
        return env.get(name, "")

    return _VAR.sub(one, value)


def read_env_file(path: Path) -> dict[str, str]:
    """A Compose `.env` file: KEY=VALUE lines, `#` comments."""
    env = {}
    for line in path.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            key, sep, value = line.partition("=")
            if not sep:
                raise ValueError(f"{path}: not KEY=VALUE: {line}")
            env[key.strip()] = value.strip()
    return env


def compose(env: dict[str, str]) -> dict:
    import yaml  # installed by deploy/validate.sh (with kubernetes-validate)

    return interpolate(yaml.safe_load(COMPOSE_FILE.read_text()), env)


def service_image(service: dict) -> Image:
    build = service["build"]
    return image(COMPOSE_FILE.parent / build["context"] / build["dockerfile"])


def _environment(service: dict) -> dict[str, str]:
    env = service.get("environment") or {}
    if isinstance(env, list):
        env = dict(item.split("=", 1) for item in env)
    return {k: "" if v is None else str(v) for k, v in env.items()}


def container(service: dict) -> tuple[list[str], dict[str, str]]:
    """argv and environment of a service's container: the image's ENTRYPOINT and CMD
    unless the service overrides them, the image's ENV overlaid with the service's."""
    img = service_image(service)
    entrypoint = service.get("entrypoint", img.entrypoint)
    cmd = service.get("command", img.cmd if "entrypoint" not in service else [])
    for name, value in (("entrypoint", entrypoint), ("command", cmd)):
        if isinstance(value, str):
            raise ValueError(f"compose {name} must be a list (exec form): {value}")
    return [*entrypoint, *cmd], {**img.env, **_environment(service)}


def port_of(address: str) -> int:
    return int(address.rsplit(":", 1)[1])


# ---- cross-reference checks -------------------------------------------------------


def _k8s_docs() -> dict[str, dict]:
    import yaml

    docs = {}
    for path in sorted(K8S.glob("*.yaml")):
        if path.name == "kustomization.yaml":
            continue  # kustomize config, not a resource
        for doc in yaml.safe_load_all(path.read_text()):
            if doc:
                docs[f"{path.name}:{doc['kind']}/{doc['metadata'].get('name', '')}"] = doc
    return docs


def _find(docs: dict[str, dict], kind: str, name: str) -> dict:
    matches = [d for d in docs.values() if d["kind"] == kind and d["metadata"].get("name") == name]
    if len(matches) != 1:
        raise LookupError(f"k8s: expected one {kind} {name}, found {len(matches)}")
    return matches[0]


def check(rendered: dict) -> list[str]:
    """Problems in the deploy files; `rendered` is `docker-compose config --format json`."""
    import yaml

    problems: list[str] = []

    def expect(ok: bool, message: str) -> None:
        if not ok:
            problems.append(message)

    # Compose: the worker reaches the server's gRPC port by its service name.
    server, worker = rendered["services"]["server"], rendered["services"]["worker"]
    srv_env, wrk_env = server["environment"], worker["environment"]
    grpc_port, metrics_port = port_of(srv_env["STIRL_LISTEN"]), port_of(srv_env["STIRL_METRICS_LISTEN"])
    expect(wrk_env["STIRL_SERVER"] == f"server:{grpc_port}", f"compose: worker STIRL_SERVER {wrk_env['STIRL_SERVER']} is not server:{grpc_port}")
    expect(srv_env["STIRL_WORKER_TOKEN"] == wrk_env["STIRL_WORKER_TOKEN"], "compose: server and worker STIRL_WORKER_TOKEN differ")
    expect(worker.get("depends_on", {}).get("server", {}).get("condition") == "service_healthy", "compose: worker must depend on server: service_healthy")
    expect(any(v["target"] == srv_env["STIRL_DATA_DIR"] and v["type"] == "volume" for v in server.get("volumes", [])), "compose: STIRL_DATA_DIR is not on a named volume")
    expect({p["target"] for p in server.get("ports", [])} == {grpc_port, metrics_port}, "compose: published ports are not the gRPC and metrics ports")
    expect("container_name" not in worker, "compose: a worker container_name breaks --scale")
    server_img = image(DEPLOY / "Dockerfile.server")
    expect(server["healthcheck"]["test"] == ["CMD", *server_img.healthcheck], "compose: server healthcheck differs from the image's HEALTHCHECK")
    expect(set(server_img.expose) == {grpc_port, metrics_port}, f"Dockerfile.server: EXPOSE {server_img.expose} is not {grpc_port} and {metrics_port}")
    for key in ("STIRL_LISTEN", "STIRL_METRICS_LISTEN", "STIRL_DATA_DIR"):
        expect(server_img.env.get(key) == srv_env[key], f"Dockerfile.server ENV {key} differs from compose")
    for container_path in server_img.copies.values():
        expect((ROOT / container_path).exists(), f"Dockerfile.server: COPY {container_path}: no such file")

    # libtorch: the image installs what scripts/setup.sh installs.
    setup = (ROOT / "scripts" / "setup.sh").read_text()
    torch = re.search(r"^TORCH_VERSION=(\S+)", setup, re.MULTILINE).group(1)
    expect(server_img.args.get("TORCH_VERSION") == torch, f"Dockerfile.server: TORCH_VERSION is not scripts/setup.sh's {torch}")
    dockerfile_text = (DEPLOY / "Dockerfile.server").read_text()
    for pin in re.findall(r"nvidia-[a-z-]+==[0-9.]+", setup):
        expect(pin in dockerfile_text, f"Dockerfile.server: lacks scripts/setup.sh's pin {pin}")

    # Image tags: the workspace version, in compose and in the kustomization.
    version = re.search(r'^\[workspace\.package\][^\[]*?^version = "([^"]+)"', (ROOT / "Cargo.toml").read_text(), re.MULTILINE | re.DOTALL).group(1)
    for name, svc in (("stirl-server", server), ("stirl-worker", worker)):
        expect(svc["image"] == f"{name}:{version}", f"compose: image {svc['image']} is not {name}:{version}")

    # Kubernetes.
    docs = _k8s_docs()
    kustomization = yaml.safe_load((K8S / "kustomization.yaml").read_text())
    listed = set(kustomization["resources"])
    for res in listed:
        expect((K8S / res).exists(), f"k8s: kustomization lists missing {res}")
    unlisted = {p.name for p in K8S.glob("*.yaml")} - listed - {"kustomization.yaml", "secret.example.yaml"}
    expect(not unlisted, f"k8s: not in kustomization.yaml: {sorted(unlisted)}")
    expect("secret.example.yaml" not in listed, "k8s: the example Secret must not be applied by kustomization")
    for img in kustomization.get("images", []):
        expect(img.get("newTag") == version, f"k8s: kustomization image {img['name']} tag is not {version}")

    secret = _find(docs, "Secret", "stirl-tokens")
    dep_server, dep_worker = _find(docs, "Deployment", "stirl-server"), _find(docs, "Deployment", "stirl-worker")
    service = _find(docs, "Service", "stirl-server")
    expect(dep_server["spec"]["replicas"] == 1 and dep_server["spec"]["strategy"]["type"] == "Recreate", "k8s: the server needs 1 replica and the Recreate strategy (SQLite on a RWO volume)")

    def container_of(dep: dict) -> dict:
        return dep["spec"]["template"]["spec"]["containers"][0]

    def env_of(dep: dict) -> dict[str, dict]:
        return {e["name"]: e for e in container_of(dep).get("env", [])}

    for dep in (dep_server, dep_worker):
        name = dep["metadata"]["name"]
        expect(container_of(dep)["image"] == f"{name}:{version}", f"k8s: {name} image is not {name}:{version}")
        for env in env_of(dep).values():
            ref = env.get("valueFrom", {}).get("secretKeyRef")
            if ref:
                expect(ref["name"] == "stirl-tokens" and ref["key"] in secret["stringData"], f"k8s: {name} {env['name']} refers to a key stirl-tokens lacks")
    expect(set(env_of(dep_server)) == set(srv_env), f"k8s: server env {sorted(env_of(dep_server))} differs from compose {sorted(srv_env)}")
    k_env = env_of(dep_server)
    expect(env_of(dep_worker)["STIRL_WORKER_TOKEN"].get("valueFrom") == k_env["STIRL_WORKER_TOKEN"].get("valueFrom"), "k8s: server and workers read different worker tokens")
    expect(k_env["STIRL_CLIENT_TOKEN"]["valueFrom"] != k_env["STIRL_WORKER_TOKEN"]["valueFrom"], "k8s: client and worker tokens must be different keys")
    k_grpc = port_of(k_env["STIRL_LISTEN"]["value"])
    ports = {p["name"]: p["containerPort"] for p in container_of(dep_server)["ports"]}
    expect(ports.get("grpc") == k_grpc and ports.get("metrics") == port_of(k_env["STIRL_METRICS_LISTEN"]["value"]), "k8s: server containerPorts differ from STIRL_LISTEN / STIRL_METRICS_LISTEN")
    for probe in ("startupProbe", "readinessProbe", "livenessProbe"):
        expect(container_of(dep_server).get(probe, {}).get("grpc", {}).get("port") == k_grpc, f"k8s: server {probe} is not a gRPC probe on {k_grpc}")
    svc_port = {p["name"]: p for p in service["spec"]["ports"]}["grpc"]
    expect(svc_port["targetPort"] in ("grpc", k_grpc), "k8s: the Service's grpc port does not target the server's")
    expect(env_of(dep_worker)["STIRL_SERVER"]["value"] == f"{service['metadata']['name']}:{svc_port['port']}", "k8s: worker STIRL_SERVER is not the Service")
    labels = dep_server["spec"]["template"]["metadata"]["labels"]
    expect(all(labels.get(k) == v for k, v in service["spec"]["selector"].items()), "k8s: the Service selects no server pod")
    claims = [v["persistentVolumeClaim"]["claimName"] for v in dep_server["spec"]["template"]["spec"]["volumes"] if "persistentVolumeClaim" in v]
    for claim in claims:
        _find(docs, "PersistentVolumeClaim", claim)
    mounts = {m["mountPath"] for m in container_of(dep_server)["volumeMounts"]}
    expect(k_env["STIRL_DATA_DIR"]["value"] in mounts, "k8s: STIRL_DATA_DIR is not a mounted volume")
    return problems


def main(argv: list[str]) -> int:
    rendered = json.loads(Path(argv[1]).read_text())
    try:
        problems = check(rendered)
    except (LookupError, KeyError, ValueError) as e:
        problems = [f"{type(e).__name__}: {e}"]
    for p in problems:
        print(f"deploy: {p}", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
