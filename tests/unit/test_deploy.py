"""docker-compose.yml and deploy/ checked against the services' config, since Docker cannot run here.

Every CLOUDSKETCH_* variable in the compose file must be one that services.core.config reads for
that service's section, with a value it accepts; the ports the services listen on must be the
ones their health checks probe and the other services' *_ADDRESS variables name; the Dockerfile
must install what scripts/setup_system.sh and the Makefile install. deploy/healthcheck.py and
deploy/init-index.sh run for real against a live service and a temporary model store. deploy/k8s
is validated against the Kubernetes schemas (kubernetes-validate, strict, offline), as written and
as `kubectl kustomize` renders it, and checked for what a cluster operator expects.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import re
import shlex
import socket
import subprocess
import sys
import typing
from concurrent import futures
from pathlib import Path, PurePosixPath
from urllib.parse import urlparse

import grpc
import pytest

from services.core.config import ENV_PREFIX, ServiceConfig, load_section
from services.core.defaults import METRICS_PORTS

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "docker-compose.yml"
DOCKERFILE = ROOT / "deploy" / "Dockerfile"
HEALTHCHECK = ROOT / "deploy" / "healthcheck.py"
INIT_INDEX = ROOT / "deploy" / "init-index.sh"

GRPC_SERVICES = ("render", "retrieval", "align", "session")
# compose service -> the config sections its process reads (the index job runs `cloudsketch index
# build`, which reads the retrieval and the render section)
SECTIONS = {
    "render": ("render",),
    "retrieval": ("retrieval",),
    "align": ("align",),
    "session": ("session",),
    "index": ("retrieval", "render"),
}
ONE_SHOT = {"index"}
MILVUS = "milvus"  # Milvus standalone, for the milvus index backend (a compose profile)
CREDENTIALS = "credentials"  # the compose job that makes the auth secret and TLS files (Kubernetes: a Secret)
CREDENTIALS_MOUNT = PurePosixPath("/data/credentials")
INTERNAL = ("render", "retrieval", "align")  # they require client certificates (mTLS)
MODELS_VOLUME, INDEX_VOLUME = "models", "index"
# which services may write to which volume (retrieval's AddModels writes models and the index)
WRITERS = {MODELS_VOLUME: {"retrieval", "index"}, INDEX_VOLUME: {"retrieval", "index"}}
# Callers resolve these through DNS to every replica and round-robin over them (services.core.service_config).
DNS_SCHEME = "dns:///"
REPLICATED = ("render", "align")  # compose runs several; retrieval one, as AddModels changes its own index
HEADLESS = ("render", "align", "retrieval")  # Kubernetes Services that answer with every ready pod


# --- reading the files --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def compose() -> dict:
    yaml = pytest.importorskip("yaml", reason="PyYAML is in the dev extra: pip install -e '.[dev]'")
    return yaml.safe_load(COMPOSE.read_text())


@pytest.fixture(scope="module")
def services(compose) -> dict:
    return compose["services"]


def environment(svc: dict) -> dict[str, str]:
    """A service's variables as compose passes them with no host variables set: ${NAME:-default}
    is its default."""
    env = svc.get("environment") or {}
    if isinstance(env, list):
        env = dict(item.split("=", 1) for item in env)
    return {k: "" if v is None else re.sub(r"\$\{\w+:-([^}]*)\}", r"\1", str(v)) for k, v in env.items()}


def config_class(section: str):
    """The ServiceConfig subclass of services/<section>/config.py, or None while it does not exist."""
    module_name = f"services.{section}.config"
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name in (module_name, f"services.{section}"):
            return None
        raise
    classes = [
        c
        for c in vars(module).values()
        if isinstance(c, type)
        and issubclass(c, ServiceConfig)
        and dataclasses.is_dataclass(c)
        and c.__module__ == module_name
    ]
    assert len(classes) == 1, f"{module_name}: expected one ServiceConfig subclass, found {classes}"
    return classes[0]


def require_config(section: str):
    cls = config_class(section)
    if cls is None:
        pytest.skip(f"services/{section}/config.py does not exist yet; its compose settings are checked once it does")
    return cls


def env_names(cls, section: str) -> set[str]:
    """Every variable services.core.config.load_section reads for `cls` in `section`."""
    hints = typing.get_type_hints(cls)
    names = set()
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            names |= env_names(hints[f.name], f.name)
        else:
            names.add(f"{ENV_PREFIX}{section}_{f.name}".upper())
            names |= set(f.metadata.get("env", ()))
    return names


def service_config(services: dict, name: str):
    """The config the service's process would load from its compose environment."""
    return load_section(require_config(name), name, env=environment(services[name]))


def listen_port(services: dict, name: str) -> int:
    return service_config(services, name).port


def split_address(value: str) -> tuple[str, int]:
    """(host, port) of HOST:PORT or of the gRPC target dns:///HOST:PORT."""
    host, _, port = value.removeprefix(DNS_SCHEME).rpartition(":")
    assert host and port.isdigit(), f"{value!r} is not HOST:PORT"
    return host, int(port)


def as_list(command) -> list[str]:
    return shlex.split(command) if isinstance(command, str) else [str(c) for c in command]


def mounts(svc: dict) -> dict[str, tuple[str, bool]]:
    """Named volume -> (mount target, read-only) for a service's volumes."""
    out = {}
    for v in svc.get("volumes") or []:
        if isinstance(v, dict):
            source, target, ro = v.get("source"), v["target"], bool(v.get("read_only"))
        else:
            parts = v.split(":")
            source, target = parts[0], parts[1]
            ro = len(parts) > 2 and "ro" in parts[2].split(",")
        if source and not source.startswith((".", "/", "~")):
            out[source] = (target, ro)
    return out


def address_variables(services: dict):
    """(service, variable, value) for every *_ADDRESS variable in the compose file."""
    for name, svc in services.items():
        for key, value in environment(svc).items():
            if key.startswith(ENV_PREFIX) and key.endswith("_ADDRESS"):
                yield name, key, value


def dockerfile_instructions() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) with continuation lines joined and comments dropped."""
    out, pending = [], ""
    for line in DOCKERFILE.read_text().splitlines():
        if not pending and (not line.strip() or line.lstrip().startswith("#")):
            continue
        if line.rstrip().endswith("\\"):
            pending += line.rstrip()[:-1] + " "
            continue
        full = (pending + line).strip()
        pending = ""
        word, _, rest = full.partition(" ")
        out.append((word.upper(), rest.strip()))
    return out


# --- the compose file -----------------------------------------------------------------------------
def test_every_service_is_there(services):
    assert set(GRPC_SERVICES) | {"redis"} <= set(services)
    known = set(GRPC_SERVICES) | {"redis", CREDENTIALS, MILVUS} | ONE_SHOT
    assert set(services) <= known, "a service this test does not know"


@pytest.mark.parametrize("name", GRPC_SERVICES)
def test_service_runs_its_cli_command_from_the_image(services, name):
    from clients.cli.services import SERVICES

    require_config(name)
    svc = services[name]
    assert as_list(svc["command"]) == ["serve", name]
    assert name in SERVICES, f"`cloudsketch serve {name}` does not exist (clients/cli/services.py)"
    image = services["session"]["image"]
    assert svc["image"] == image, "one image for all services"
    build = svc["build"]
    assert (ROOT / build["context"] / build["dockerfile"]).resolve() == DOCKERFILE
    entrypoint = [i for i in dockerfile_instructions() if i[0] == "ENTRYPOINT"]
    assert entrypoint and "cloudsketch" in entrypoint[-1][1]


@pytest.mark.parametrize("name", [*GRPC_SERVICES, *ONE_SHOT])
def test_every_variable_is_a_config_field_with_a_valid_value(services, name):
    env = environment(services[name])
    known = {f"{ENV_PREFIX}CONFIG"}
    for section in SECTIONS[name]:
        cls = require_config(section)
        known |= env_names(cls, section)
        load_section(cls, section, env=env)  # raises ValueError naming a variable it cannot read
    unknown = sorted(k for k in env if k.startswith(ENV_PREFIX) and k not in known)
    assert not unknown, f"{name}: no config field reads {unknown}"


@pytest.mark.parametrize("name", GRPC_SERVICES)
def test_services_listen_on_all_interfaces_with_their_stores(services, name):
    cfg = service_config(services, name)
    assert cfg.host == "0.0.0.0", f"{name} would listen on {cfg.host}: unreachable from other containers"
    assert cfg.model_dir is not None, f"{name}: no model store ({ENV_PREFIX}{name.upper()}_MODEL_DIR)"
    if name == "retrieval":
        assert cfg.index_dir is not None


@pytest.mark.parametrize("name", GRPC_SERVICES)
def test_health_check_probes_the_port_the_service_listens_on(services, name):
    test = as_list(services[name]["healthcheck"]["test"])
    assert test[0] in ("CMD", "CMD-SHELL")
    assert "/app/deploy/healthcheck.py" in test
    targets = [a for a in test if re.fullmatch(r"[\w.-]+:\d+", a)]
    assert len(targets) == 1, f"{name}: expected one HOST:PORT in {test}"
    host, port = split_address(targets[0])
    assert host in ("127.0.0.1", "localhost")
    assert port == listen_port(services, name)


def test_addresses_point_at_the_ports_services_listen_on(services):
    found = list(address_variables(services))
    assert {(s, k) for s, k, _ in found} >= {
        ("retrieval", "CLOUDSKETCH_RETRIEVAL_RENDER_ADDRESS"),
        ("session", "CLOUDSKETCH_SESSION_RENDER_ADDRESS"),
        ("session", "CLOUDSKETCH_SESSION_RETRIEVAL_ADDRESS"),
        ("session", "CLOUDSKETCH_SESSION_ALIGN_ADDRESS"),
    }
    for name, key, value in found:
        host, port = split_address(value)
        target = key.removesuffix("_ADDRESS").rsplit("_", 1)[-1].lower()  # ..._RENDER_ADDRESS -> render
        assert host == target, f"{name} {key}={value}: expected the compose service {target!r}"
        assert port == listen_port(services, target), f"{name} {key}={value}: {target} listens elsewhere"


def test_callers_spread_calls_over_the_replicas(services):
    for name, key, value in address_variables(services):
        assert value.startswith(DNS_SCHEME), f"{name} {key}={value}: one connection, not every replica"
    for name in REPLICATED:
        assert int(services[name].get("deploy", {}).get("replicas", 1)) >= 2, f"{name} runs one replica"
        assert "container_name" not in services[name] and not services[name].get("ports")  # one per replica


def test_session_reaches_redis(services):
    url = urlparse(environment(services["session"])["CLOUDSKETCH_REDIS_URL"])
    assert url.scheme == "redis" and url.hostname == "redis" and (url.port or 6379) == 6379
    if config_class("session") is not None:
        assert service_config(services, "session").redis_url == url.geturl()


def test_redis_keeps_an_append_only_file_on_a_volume(services, compose):
    redis = services["redis"]
    assert redis["image"].split(":")[0] == "redis" and redis["image"].split(":")[1].startswith("7")
    command = as_list(redis["command"])
    assert "--appendonly" in command and command[command.index("--appendonly") + 1] == "yes"
    volume, (target, read_only) = next(iter(mounts(redis).items()))
    assert target == "/data" and not read_only and volume in compose["volumes"]


def test_every_long_running_service_has_a_health_check(services):
    for name, svc in services.items():
        if name in ONE_SHOT or name == CREDENTIALS:
            continue
        check = svc.get("healthcheck")
        assert check and not check.get("disable") and check.get("test"), f"{name} has no health check"


def test_only_session_publishes_a_port(services):
    published = {name for name, svc in services.items() if svc.get("ports")}
    assert published == {"session"}
    ports = services["session"]["ports"]
    assert len(ports) == 1
    container_port = int(str(ports[0]).split(":")[-1].split("/")[0])
    assert container_port == listen_port(services, "session")
    assert str(ports[0]).startswith("127.0.0.1:"), "published beyond this host: see deploy/README.md first"


@pytest.mark.parametrize("name", GRPC_SERVICES)
def test_services_serve_tls_and_check_tokens_with_the_credentials_jobs_files(services, name):
    cfg = service_config(services, name)
    files = [cfg.auth.secret_file, cfg.tls.cert_file, cfg.tls.key_file, cfg.tls.ca_file]
    assert all(f is not None for f in files), f"{name}: TLS or the auth secret is not configured"
    assert cfg.tls.require_client_cert == (name in INTERNAL)
    volume = {v: mount for v, mount in mounts(services[name]).items() if PurePosixPath(mount[0]) == CREDENTIALS_MOUNT}
    assert volume and all(read_only for _, read_only in volume.values()), f"{name}: credentials not mounted read-only"
    (credentials_volume,) = volume
    assert credentials_volume in mounts(services[CREDENTIALS])
    job = " ".join(as_list(services[CREDENTIALS]["entrypoint"]))
    for f in files:
        assert CREDENTIALS_MOUNT in PurePosixPath(f).parents and (str(f) in job or str(f.parent) in job), f
    assert (services[name]["depends_on"][CREDENTIALS]["condition"]) == "service_completed_successfully"


def test_depends_on_waits_for_what_a_service_calls(services):
    def needs(name: str) -> dict[str, str]:
        deps = services[name].get("depends_on") or {}
        return (
            {d: "service_started" for d in deps}
            if isinstance(deps, list)
            else {d: spec.get("condition", "service_started") for d, spec in deps.items()}
        )

    for name, key, value in address_variables(services):
        target = split_address(value)[0]
        assert needs(name).get(target) == "service_healthy", f"{name} calls {target} ({key}) before it is healthy"
    assert needs("session").get("redis") == "service_healthy"
    assert needs("retrieval").get("index") == "service_completed_successfully"
    for name in services:
        for dep, condition in needs(name).items():
            assert dep in services, f"{name} depends on an unknown service {dep}"
            if condition == "service_healthy":
                assert services[dep].get("healthcheck", {}).get("test"), f"{dep} has no health check to wait for"

    def visit(name, path):  # compose refuses cycles; so does this test
        assert name not in path, f"dependency cycle {' -> '.join([*path, name])}"
        for dep in needs(name):
            visit(dep, [*path, name])

    for name in services:
        visit(name, [])


def test_volumes_declared_and_mounted_as_each_service_needs(services, compose):
    declared = set(compose.get("volumes") or {})
    assert {MODELS_VOLUME, INDEX_VOLUME} <= declared
    for name, svc in services.items():
        for volume, (_, read_only) in mounts(svc).items():
            assert volume in declared, f"{name} mounts the undeclared volume {volume}"
            if volume in WRITERS:
                assert read_only == (name not in WRITERS[volume]), (
                    f"{name} mounts {volume} {'read-only' if read_only else 'read-write'}"
                )
    for name in [*GRPC_SERVICES, *ONE_SHOT]:
        svc_mounts = mounts(services[name])
        env = environment(services[name])
        assert MODELS_VOLUME in svc_mounts, f"{name} has no model store"
        for key, value in env.items():
            if key.endswith("_MODEL_DIR"):
                assert value == svc_mounts[MODELS_VOLUME][0], f"{name} {key}={value} is not the models volume"
            if key.endswith("_INDEX_DIR"):
                # The index is saved to a temporary sibling and renamed into place: that sibling must
                # be on the volume too, so the index is a directory inside the mount, not the mount.
                mount = PurePosixPath(svc_mounts[INDEX_VOLUME][0])
                assert mount in PurePosixPath(value).parents, f"{name} {key}={value} is not inside {mount}"
    index_dirs = {environment(services[n])["CLOUDSKETCH_RETRIEVAL_INDEX_DIR"] for n in ("retrieval", "index")}
    assert len(index_dirs) == 1, f"the index job and retrieval disagree on the index: {index_dirs}"


def test_render_platform_is_a_known_one(services):
    from services.render.pyrender_renderer import PLATFORMS

    for name in ("render", "index"):
        assert environment(services[name])["CLOUDSKETCH_RENDER_PLATFORM"] in PLATFORMS


def test_the_index_job_runs_the_init_script_in_the_image(services):
    job = services["index"]
    assert as_list(job["entrypoint"]) == ["/app/deploy/init-index.sh"]
    assert job["image"] == services["retrieval"]["image"]
    assert str(job.get("restart", "no")) in ("no", "False", "false")
    assert os.access(INIT_INDEX, os.X_OK)


# --- the Dockerfile -----------------------------------------------------------------------------
def test_dockerfile_base_and_system_packages():
    instructions = dockerfile_instructions()
    assert re.fullmatch(r"python:3\.11-slim(-\w+)?", [a for i, a in instructions if i == "FROM"][0])
    script = (ROOT / "scripts" / "setup_system.sh").read_text()
    wanted = set(re.search(r"PKGS=\(([^)]*)\)", script).group(1).split()) - {"redis-server"}  # tests only
    assert wanted, "no packages found in scripts/setup_system.sh"
    installed = set()
    for instruction, args in instructions:
        if instruction == "RUN" and "apt-get install" in args:
            installed |= set(args.split())
    assert wanted <= installed, f"Dockerfile does not apt-get install {sorted(wanted - installed)}"


def test_dockerfile_installs_with_constraints_what_pyproject_lists():
    runs = [a for i, a in dockerfile_instructions() if i == "RUN"]
    pip = [cmd.strip() for run in runs for cmd in run.split("&&") if "pip install" in cmd]
    assert pip and all("-c constraints.txt" in cmd for cmd in pip), f"a pip install without constraints: {pip}"
    assert any("-r /tmp/requirements.txt" in cmd for cmd in pip), "pyproject.toml's dependencies are not installed"
    assert any(cmd.split()[-1] == "." for cmd in pip), "the project itself is not installed"
    for makefile_pip in re.findall(r"pip install[^\n]*", (ROOT / "Makefile").read_text()):
        assert "--no-deps" not in makefile_pip, f"the Makefile installs something the image does not: {makefile_pip}"


def test_dockerfile_copies_what_exists_and_what_compose_runs():
    copied: dict[str, str] = {}
    for instruction, args in dockerfile_instructions():
        if instruction != "COPY":
            continue
        *sources, dest = [a for a in args.split() if not a.startswith("--")]
        for src in sources:
            assert (ROOT / src).exists(), f"COPY {src}: no such file in the repository"
            target = PurePosixPath("/app") / dest if not dest.startswith("/") else PurePosixPath(dest)
            if dest.endswith("/") or len(sources) > 1:
                target = target / PurePosixPath(src).name
            copied[str(target)] = src
    assert copied.get("/app/deploy/healthcheck.py") == "deploy/healthcheck.py"
    assert copied.get("/app/deploy/init-index.sh") == "deploy/init-index.sh"
    assert "constraints.txt" in copied.values() and "pyproject.toml" in copied.values()
    ignore = (ROOT / "deploy" / "Dockerfile.dockerignore").read_text().split()
    assert ".venv" in ignore and ".git" in ignore


# --- deploy/healthcheck.py against real servers ---------------------------------------------------
def probe(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(HEALTHCHECK), *args], capture_output=True, text=True, timeout=60)


def test_healthcheck_passes_against_a_live_align_service():
    from services.align.server import AlignService, load_config
    from services.core.server import serve

    service = AlignService(load_config(port=0))
    try:
        with serve(service.bindings, service.config) as (_, port):
            address = f"127.0.0.1:{port}"
            ok = probe(address)
            assert ok.returncode == 0, ok.stderr
            assert "SERVING" in ok.stdout
            assert probe(address, "--service", "cloudsketch.v1.Align").returncode == 0
            unknown = probe(address, "--service", "cloudsketch.v1.NoSuchService")
            assert unknown.returncode == 1 and "NOT_FOUND" in unknown.stderr
    finally:
        service.close()


def test_healthcheck_speaks_mtls_with_the_services_own_files(tmp_path):
    from services.align.server import AlignService, load_config
    from services.core.server import serve
    from services.core.tls import ensure_certificates

    certs = ensure_certificates(tmp_path)
    service = AlignService(load_config(port=0, tls=certs.server_config(require_client_cert=True)))
    env = {
        "CLOUDSKETCH_TLS_CA_FILE": str(certs.ca_file),
        "CLOUDSKETCH_TLS_CERT_FILE": str(certs.cert_file),
        "CLOUDSKETCH_TLS_KEY_FILE": str(certs.key_file),
    }
    try:
        with serve(service.bindings, service.config) as (_, port):
            address = f"127.0.0.1:{port}"
            ok = subprocess.run(
                [sys.executable, str(HEALTHCHECK), address],
                capture_output=True,
                text=True,
                timeout=60,
                env={**os.environ, **env},
            )
            assert ok.returncode == 0 and "SERVING" in ok.stdout, ok.stderr
            assert probe(address, "--timeout", "2").returncode == 1  # plaintext: refused
    finally:
        service.close()


def test_healthcheck_fails_against_a_closed_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed when the block ends: nothing listens there
    result = probe(f"127.0.0.1:{port}", "--timeout", "2")
    assert result.returncode == 1
    assert "UNAVAILABLE" in result.stderr or "DEADLINE_EXCEEDED" in result.stderr


def test_healthcheck_fails_when_the_server_is_not_serving():
    from grpc_health.v1 import health, health_pb2, health_pb2_grpc

    server = grpc.server(futures.ThreadPoolExecutor(max_workers=2))
    servicer = health.HealthServicer()
    health_pb2_grpc.add_HealthServicer_to_server(servicer, server)
    port = server.add_insecure_port("127.0.0.1:0")
    server.start()
    try:
        servicer.set("", health_pb2.HealthCheckResponse.NOT_SERVING)
        result = probe(f"127.0.0.1:{port}")
        assert result.returncode == 1 and "NOT_SERVING" in result.stderr
    finally:
        server.stop(0)


# --- deploy/init-index.sh with the index job's own environment ------------------------------------
def init_index_env(services, tmp_path, **extra) -> dict[str, str]:
    """The index job's compose environment, its volumes mapped to folders under tmp_path."""
    job = services["index"]
    volume_dirs = {target: tmp_path / volume for volume, (target, _) in mounts(job).items()}
    env = {k: v for k, v in os.environ.items() if not k.startswith(ENV_PREFIX)}
    for key, value in environment(job).items():
        for target, local in volume_dirs.items():
            if value == target or value.startswith(target + "/"):
                value = str(local) + value[len(target) :]
        env[key] = value
    env.update(extra)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"  # python, cloudsketch
    for local in volume_dirs.values():
        local.mkdir(exist_ok=True)
    return env


def run_init_index(env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run([str(INIT_INDEX)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)


def test_init_index_skips_an_existing_index(services, tmp_path):
    # SEED_DEMO_MODELS=0: should it not skip, it fails at once instead of building for minutes.
    env = init_index_env(services, tmp_path, SEED_DEMO_MODELS="0")
    index = Path(env["CLOUDSKETCH_RETRIEVAL_INDEX_DIR"])
    index.mkdir(parents=True)
    (index / "manifest.json").write_text("{}")
    result = run_init_index(env)
    assert result.returncode == 0, result.stderr
    assert "built already" in result.stdout


def test_init_index_without_models_or_seeding_fails_clearly(services, tmp_path):
    env = init_index_env(services, tmp_path, SEED_DEMO_MODELS="0")
    result = run_init_index(env)
    assert result.returncode == 1
    assert "no models in" in result.stderr
    assert not Path(env["CLOUDSKETCH_RETRIEVAL_INDEX_DIR"]).exists()


@pytest.mark.slow
def test_init_index_seeds_and_builds_an_index_retrieval_can_load(services, tmp_path):
    from services.retrieval.index import SketchIndex

    small = {
        "SEED_DEMO_VARIANTS": "1",
        "CLOUDSKETCH_RETRIEVAL_VIEW_SET": "fibonacci-6",
        "CLOUDSKETCH_RETRIEVAL_VOCAB_SIZE": "16",
    }
    env = init_index_env(services, tmp_path, **small)
    result = run_init_index(env)
    assert result.returncode == 0, result.stdout + result.stderr
    index = SketchIndex.load(env["CLOUDSKETCH_RETRIEVAL_INDEX_DIR"])
    model_files = [p for p in Path(env["CLOUDSKETCH_RETRIEVAL_MODEL_DIR"]).glob("*/*") if not p.name.startswith(".")]
    assert index.model_count == len(model_files) >= 5
    again = run_init_index(env)
    assert again.returncode == 0 and "built already" in again.stdout


# --- deploy/k8s: the same services, settings and ports as the compose file ---------------------------
K8S = ROOT / "deploy" / "k8s"
K8S_SHARDED = ROOT / "deploy" / "k8s-index-sharded"  # an overlay: the same stack, its index built in shards


@pytest.fixture(scope="module")
def k8s() -> dict[tuple[str, str], dict]:
    yaml = pytest.importorskip("yaml", reason="PyYAML is in the dev extra: pip install -e '.[dev]'")
    docs = {}
    for path in sorted(K8S.glob("*.yaml")):
        for doc in yaml.safe_load_all(path.read_text()):
            if doc:
                key = (doc["kind"], doc["metadata"]["name"] if "metadata" in doc else path.name)
                assert key not in docs, f"{key} defined twice"
                docs[key] = doc
    return docs


def pod_spec(k8s, kind: str, name: str) -> dict:
    return k8s[(kind, name)]["spec"]["template"]["spec"]


def container_env(container: dict) -> tuple[dict[str, str], dict[str, dict]]:
    """(name -> value, name -> secretKeyRef) of a container's env."""
    env = container.get("env", [])
    return (
        {e["name"]: str(e["value"]) for e in env if "value" in e},
        {e["name"]: e["valueFrom"]["secretKeyRef"] for e in env if "valueFrom" in e},
    )


def test_kustomization_lists_every_manifest(k8s):
    listed = set(k8s[("Kustomization", "kustomization.yaml")]["resources"])
    assert listed == {p.name for p in K8S.glob("*.yaml")} - {"kustomization.yaml"}


@pytest.mark.parametrize("name", [*GRPC_SERVICES, *ONE_SHOT])
def test_k8s_settings_are_the_compose_ones(k8s, services, name):
    kind = "Job" if name in ONE_SHOT else "Deployment"
    container = pod_spec(k8s, kind, f"cloudsketch-{name}" if name in ONE_SHOT else name)["containers"][0]
    values, from_secrets = container_env(container)
    want = environment(services[name])
    if "CLOUDSKETCH_REDIS_URL" in want:  # the same Redis, with the password of its Secret (test_k8s_redis_...)
        url = urlparse(values.pop("CLOUDSKETCH_REDIS_URL"))
        compose_url = urlparse(want.pop("CLOUDSKETCH_REDIS_URL"))
        assert (url.hostname, url.port, url.path) == (compose_url.hostname, compose_url.port, compose_url.path)
    assert values == want
    assert not any(k.startswith(ENV_PREFIX) for k in from_secrets), "settings come from files or values"
    if name in ONE_SHOT:
        assert container["command"] == as_list(services[name]["entrypoint"])
    else:
        assert container["args"] == as_list(services[name]["command"])


@pytest.mark.parametrize("name", GRPC_SERVICES)
def test_k8s_probes_and_service_use_the_listening_port(k8s, services, name):
    port = listen_port(services, name)
    container = pod_spec(k8s, "Deployment", name)["containers"][0]
    named = {p["name"]: p["containerPort"] for p in container["ports"]}
    assert named.pop("metrics") == METRICS_PORTS[name]  # Prometheus's, named by the pod's annotation
    annotations = k8s[("Deployment", name)]["spec"]["template"]["metadata"]["annotations"]
    assert annotations["prometheus.io/port"] == str(METRICS_PORTS[name])
    assert list(named.values()) == [port]
    for probe_kind in ("startupProbe", "readinessProbe", "livenessProbe"):  # kubelet's gRPC probe speaks no TLS
        assert container[probe_kind]["exec"]["command"] == [
            "python",
            "/app/deploy/healthcheck.py",
            f"127.0.0.1:{port}",
        ], f"{name} {probe_kind}"
    (svc_port,) = k8s[("Service", name)]["spec"]["ports"]
    assert svc_port["port"] == port
    assert named.get(svc_port["targetPort"], svc_port["targetPort"]) == port
    selector = k8s[("Service", name)]["spec"]["selector"]
    labels = k8s[("Deployment", name)]["spec"]["template"]["metadata"]["labels"]
    assert selector.items() <= labels.items()


def test_k8s_addresses_name_services_and_their_ports(k8s, services):
    for _, key, value in address_variables(services):
        host, port = split_address(value)
        assert [p["port"] for p in k8s[("Service", host)]["spec"]["ports"]] == [port], key
    redis = urlparse(environment(services["session"])["CLOUDSKETCH_REDIS_URL"])
    assert [p["port"] for p in k8s[("Service", redis.hostname)]["spec"]["ports"]] == [redis.port or 6379]
    args = as_list(pod_spec(k8s, "StatefulSet", "redis")["containers"][0]["args"])
    assert args[:-2] == as_list(services["redis"]["command"]) and args[-2] == "--requirepass"


@pytest.mark.parametrize("name", HEADLESS)
def test_k8s_services_called_over_dns_are_headless(k8s, services, name):
    assert k8s[("Service", name)]["spec"].get("clusterIP") == "None"
    # an autoscaled Deployment leaves its replicas to the HorizontalPodAutoscaler's minimum
    hpa = k8s.get(("HorizontalPodAutoscaler", name))
    replicas = hpa["spec"]["minReplicas"] if hpa else k8s[("Deployment", name)]["spec"].get("replicas", 1)
    assert replicas == int(services[name].get("deploy", {}).get("replicas", 1))


@pytest.mark.parametrize("name", [*GRPC_SERVICES, *ONE_SHOT])
def test_k8s_volumes_match_the_compose_mounts(k8s, services, name):
    kind, obj = ("Job", f"cloudsketch-{name}") if name in ONE_SHOT else ("Deployment", name)
    spec = pod_spec(k8s, kind, obj)
    claims = {
        v["name"]: v["persistentVolumeClaim"]["claimName"] for v in spec["volumes"] if "persistentVolumeClaim" in v
    }
    for claim in claims.values():
        assert ("PersistentVolumeClaim", claim) in k8s, f"{name}: no claim {claim}"
    generated = {g["name"] for g in k8s[("Kustomization", "kustomization.yaml")].get("secretGenerator", [])}
    for v in spec["volumes"]:
        if "secret" in v:
            assert v["secret"]["secretName"] in generated, f"{name}: no Secret {v['secret']['secretName']}"
            claims[v["name"]] = v["secret"]["secretName"]
    scratch = {v["name"] for v in spec["volumes"] if "emptyDir" in v}  # test_k8s_root_filesystems_...
    got = {
        claims[m["name"]]: (m["mountPath"], bool(m.get("readOnly")))
        for m in spec["containers"][0]["volumeMounts"]
        if m["name"] not in scratch
    }
    want = {f"cloudsketch-{volume}": mount for volume, mount in mounts(services[name]).items()}
    assert got == want


# --- deploy/k8s: what a cluster operator expects, checked against the Kubernetes schemas ----------
# The Kubernetes version the manifests are checked against (kubernetes-validate ships its schemas).
K8S_VERSION = "1.32.0"
WORKLOADS = (
    ("Deployment", "render"),
    ("Deployment", "retrieval"),
    ("Deployment", "align"),
    ("Deployment", "session"),
    ("StatefulSet", "redis"),
    ("Job", "cloudsketch-index"),
)
AUTOSCALED = ("render", "align")
HEADLESS = ("render", "retrieval", "align")  # scaled: clients balance over their pods (gRPC round_robin)
# the throwaway files kustomization.yaml's secretGenerator reads, as `kubectl kustomize` needs them
CREDENTIAL_FILES = ("auth-secret", "tls/ca.pem", "tls/tls.pem", "tls/tls.key", "redis-password")
PINNED_TAG = re.compile(r"v?\d+\.\d+\.\d+([.-][\w.-]+)?")  # major.minor.patch at least, never `7` or `latest`


def schema_errors(docs) -> list[str]:
    kubernetes_validate = pytest.importorskip("kubernetes_validate", reason="in the dev extra: pip install -e '.[dev]'")
    errors = []
    for doc in docs:
        try:
            kubernetes_validate.validate(doc, K8S_VERSION, strict=True)
        except kubernetes_validate.ValidationError as exc:
            path = ".".join(str(p) for p in exc.path)
            errors.append(f"{doc['kind']}/{doc['metadata']['name']}: {path}: {exc.message}")
    return errors  # an unknown kind or apiVersion raises SchemaNotFoundError: the test fails on it


def kustomized(tmp_path_factory, overlay: str = "k8s") -> list[dict]:
    """`kubectl kustomize` of a copy of deploy/k8s (and its overlays beside it) with throwaway
    credentials (no network needed), rendered from deploy/<overlay>."""
    import shutil

    yaml = pytest.importorskip("yaml", reason="PyYAML is in the dev extra: pip install -e '.[dev]'")
    kubectl = shutil.which("kubectl")
    if kubectl is None:
        pytest.skip("kubectl is not installed: the kustomize render is checked where it is")
    deploy = tmp_path_factory.mktemp("deploy")
    for tree in (K8S, K8S_SHARDED):
        shutil.copytree(tree, deploy / tree.name, ignore=shutil.ignore_patterns("credentials"))
    for name in CREDENTIAL_FILES:
        (deploy / "k8s" / "credentials" / name).parent.mkdir(parents=True, exist_ok=True)
        (deploy / "k8s" / "credentials" / name).write_text(f"throwaway {name}")
    out = subprocess.run([kubectl, "kustomize", str(deploy / overlay)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return [doc for doc in yaml.safe_load_all(out.stdout) if doc]


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> list[dict]:
    return kustomized(tmp_path_factory)


def manifests(k8s) -> list[dict]:
    return [doc for (kind, _), doc in k8s.items() if kind != "Kustomization"]


def containers(spec: dict) -> list[dict]:
    return [*spec.get("initContainers", []), *spec["containers"]]


def test_k8s_manifests_validate_against_the_kubernetes_schemas(k8s):
    assert not schema_errors(manifests(k8s))
    misspelt = {"apiVersion": "v1", "kind": "Service", "metadata": {"name": "x"}, "spec": {"clusterIp": "None"}}
    assert schema_errors([misspelt]), "strict validation would let an unknown field through"


def test_kustomize_renders_offline_and_the_result_validates(rendered, k8s):
    assert not schema_errors(rendered)
    assert {(d["kind"], d["metadata"]["name"]) for d in rendered if d["kind"] != "Secret"} == {
        key for key in k8s if key[0] not in ("Kustomization",)
    }
    secrets = {d["metadata"]["name"]: set(d["data"]) for d in rendered if d["kind"] == "Secret"}
    for doc in rendered:  # kustomize renamed the generated Secrets: every reference follows
        if "template" not in doc.get("spec", {}):
            continue
        spec = doc["spec"]["template"]["spec"]
        for volume in spec.get("volumes", []):
            if "secret" in volume:
                name = volume["secret"]["secretName"]
                assert name in secrets and {i["key"] for i in volume["secret"].get("items", [])} <= secrets[name]
        for container in containers(spec):
            for ref in container_env(container)[1].values():
                assert ref["key"] in secrets.get(ref["name"], ()), f"{doc['metadata']['name']}: no Secret {ref}"


def test_images_are_pinned(rendered, k8s, services):
    import tomllib

    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    images = {
        c["image"]
        for d in rendered
        if "template" in d.get("spec", {})
        for c in containers(d["spec"]["template"]["spec"])
    }
    images |= {c["image"] for kind, name in WORKLOADS for c in containers(pod_spec(k8s, kind, name))}
    for image in images:
        name, _, tag = image.rpartition(":")
        assert name and PINNED_TAG.fullmatch(tag), f"{image}: not a pinned version tag"
        if name.endswith("cloudsketch"):
            assert tag == version, f"{image}: not the project's version {version}"
    for svc_name, svc in services.items():  # compose pulls what it does not build
        if "build" not in svc:
            assert PINNED_TAG.fullmatch(svc["image"].rpartition(":")[2]), f"compose {svc_name}: {svc['image']}"
            if "profiles" not in svc:  # an opt-in service (Milvus) comes on Kubernetes from its own chart
                assert svc["image"] in images, f"compose {svc_name} runs {svc['image']}, Kubernetes another version"


@pytest.mark.parametrize("kind,name", WORKLOADS)
def test_k8s_containers_have_resources_and_run_unprivileged(k8s, kind, name):
    spec = pod_spec(k8s, kind, name)
    assert spec["automountServiceAccountToken"] is False
    pod = spec["securityContext"]
    assert pod["runAsNonRoot"] is True and pod["runAsUser"] > 0 and pod["seccompProfile"]["type"] == "RuntimeDefault"
    for container in containers(spec):
        resources = container["resources"]
        for key in ("cpu", "memory"):
            assert key in resources["requests"] and key in resources["limits"], f"{name}/{container['name']} {key}"
        sc, where = container["securityContext"], f"{name}/{container['name']}"
        assert sc["allowPrivilegeEscalation"] is False and sc.get("privileged", False) is False, where
        assert sc["readOnlyRootFilesystem"] is True, where
        assert sc["capabilities"]["drop"] == ["ALL"] and not sc["capabilities"].get("add"), where


@pytest.mark.parametrize("kind,name", [w for w in WORKLOADS if w[1] != "redis"])
def test_k8s_root_filesystems_are_read_only_with_scratch_space(k8s, kind, name):
    # Python's tempfile and Mesa's shader cache write; everything else goes to the volumes.
    spec = pod_spec(k8s, kind, name)
    scratch = {v["name"] for v in spec["volumes"] if "emptyDir" in v}
    mounted = {m["mountPath"] for m in spec["containers"][0]["volumeMounts"] if m["name"] in scratch}
    assert mounted == {"/tmp", "/home/cloudsketch/.cache"}, name


@pytest.mark.parametrize("name", GRPC_SERVICES)
def test_every_service_has_a_disruption_budget_that_allows_drains(k8s, name):
    budget = k8s[("PodDisruptionBudget", name)]["spec"]
    assert (
        budget["selector"]["matchLabels"].items()
        <= k8s[("Deployment", name)]["spec"]["template"]["metadata"]["labels"].items()
    )
    if name in AUTOSCALED:
        replicas = k8s[("HorizontalPodAutoscaler", name)]["spec"]["minReplicas"]
    else:
        replicas = k8s[("Deployment", name)]["spec"]["replicas"]
    if "minAvailable" in budget:
        assert budget["minAvailable"] < replicas, f"{name}: no pod may ever be evicted"
    else:
        assert budget["maxUnavailable"] >= 1


@pytest.mark.parametrize("name", AUTOSCALED)
def test_render_and_align_autoscale_on_cpu(k8s, name):
    hpa = k8s[("HorizontalPodAutoscaler", name)]["spec"]
    assert hpa["scaleTargetRef"] == {"apiVersion": "apps/v1", "kind": "Deployment", "name": name}
    assert 2 <= hpa["minReplicas"] < hpa["maxReplicas"]
    assert [m["resource"]["name"] for m in hpa["metrics"]] == ["cpu"]
    deployment = k8s[("Deployment", name)]["spec"]
    assert "replicas" not in deployment, f"{name}: kubectl apply would reset the autoscaler's count"
    assert "cpu" in deployment["template"]["spec"]["containers"][0]["resources"]["requests"]


def test_scaled_services_are_headless_and_session_is_not(k8s):
    for name in HEADLESS:
        assert k8s[("Service", name)]["spec"].get("clusterIP") == "None", f"{name}: DNS would name one virtual IP"
    assert k8s[("Service", "session")]["spec"].get("clusterIP") != "None"


def test_network_policy_lets_only_session_in_from_outside(k8s, services):
    policies = [doc["spec"] for (kind, _), doc in k8s.items() if kind == "NetworkPolicy"]
    assert {"podSelector": {}, "policyTypes": ["Ingress"]} in policies, "no default deny"
    callers: dict[str, set[str]] = {}  # who calls whom, from the compose file's addresses
    for name, _, value in address_variables(services):
        callers.setdefault(split_address(value)[0], set()).add(name)
    callers.setdefault(urlparse(environment(services["session"])["CLOUDSKETCH_REDIS_URL"]).hostname, set()).add(
        "session"
    )
    for target in [*GRPC_SERVICES, "redis"]:
        rules = [
            r
            for p in policies
            if p["podSelector"].get("matchLabels") == {"app.kubernetes.io/name": target}
            for r in p.get("ingress", [])
        ]
        assert rules, f"{target}: no policy admits anyone"
        port = k8s[("Service", target)]["spec"]["ports"][0]["port"]
        for rule in rules:
            assert [p["port"] for p in rule["ports"]] == [port], f"{target}: opens another port"
            if target == "session":
                assert "from" not in rule  # the front door
            else:
                assert all(set(peer) == {"podSelector"} for peer in rule["from"]), f"{target}: reached from outside"
        allowed = {
            peer["podSelector"]["matchLabels"]["app.kubernetes.io/name"]
            for rule in rules
            for peer in rule.get("from", [])
        }
        assert allowed == callers.get(target, set()), f"{target}: admits {allowed}, called by {callers.get(target)}"


def test_k8s_redis_requires_the_password_session_sends(k8s):
    redis = pod_spec(k8s, "StatefulSet", "redis")["containers"][0]
    _, redis_secrets = container_env(redis)
    args = as_list(redis["args"])
    assert args[-2] == "--requirepass" and args[-1] == "$(REDISCLI_AUTH)"
    assert "REDISCLI_AUTH" in redis_secrets  # redis-cli (the readiness probe) authenticates with it too
    session = pod_spec(k8s, "Deployment", "session")["containers"][0]
    names = [e["name"] for e in session["env"]]
    values, session_secrets = container_env(session)
    url = urlparse(values["CLOUDSKETCH_REDIS_URL"])
    variable = re.fullmatch(r"\$\((\w+)\)", url.password).group(1)
    assert session_secrets[variable] == redis_secrets["REDISCLI_AUTH"]
    assert names.index(variable) < names.index("CLOUDSKETCH_REDIS_URL"), "Kubernetes expands earlier variables only"


# --- deploy/k8s-index-sharded: the index built by an indexed Job of shards and a merge Job ----------
@pytest.fixture(scope="module")
def sharded(tmp_path_factory) -> dict[tuple[str, str], dict]:
    return {(d["kind"], d["metadata"]["name"]): d for d in kustomized(tmp_path_factory, K8S_SHARDED.name)}


def _args(container: dict) -> dict[str, str]:
    """--name=value arguments of a container (the overlay's Jobs write them so)."""
    return dict(a[2:].split("=", 1) for a in container["args"] if a.startswith("--") and "=" in a)


def test_sharded_overlay_renders_offline_validates_and_replaces_the_one_pod_build(sharded, rendered):
    assert not schema_errors(list(sharded.values()))
    base = {(d["kind"], d["metadata"]["name"]) for d in rendered}
    assert set(sharded) == base - {("Job", "cloudsketch-index")} | {
        ("Job", "cloudsketch-index-shards"),
        ("Job", "cloudsketch-index-merge"),
    }
    secrets = {name for kind, name in sharded if kind == "Secret"}
    for job in ("cloudsketch-index-shards", "cloudsketch-index-merge"):
        spec = sharded[("Job", job)]["spec"]["template"]["spec"]
        assert all(v["secret"]["secretName"] in secrets for v in spec["volumes"] if "secret" in v)
        assert (
            spec["containers"][0]["image"]
            == sharded[("Deployment", "render")]["spec"]["template"]["spec"]["containers"][0]["image"]
        ), f"{job}: not the services' image"


def test_shard_pods_take_their_completion_index_as_their_shard_of_the_job_s_count(sharded):
    from clients.cli.main import build_parser
    from services.retrieval.shards import parse_shard

    job = sharded[("Job", "cloudsketch-index-shards")]["spec"]
    assert job["completionMode"] == "Indexed"
    container = job["template"]["spec"]["containers"][0]
    env = {e["name"]: e for e in container["env"]}
    shard = _args(container)["shard"]
    variable, count = re.fullmatch(r"\$\((\w+)\)/(\d+)", shard).groups()
    assert int(count) == job["completions"] >= job["parallelism"]
    field = env[variable]["valueFrom"]["fieldRef"]["fieldPath"]
    assert field == "metadata.annotations['batch.kubernetes.io/job-completion-index']"
    for i in range(job["completions"]):  # what each pod runs parses, and names its own shard
        args = build_parser().parse_args([a.replace(f"$({variable})", str(i)) for a in container["args"]])
        assert parse_shard(args.shard) == (i, job["completions"]) and args.func.__name__ == "_index_build"


def test_shards_draw_on_render_which_admits_them_and_the_merge_writes_what_retrieval_loads(sharded):
    shards = sharded[("Job", "cloudsketch-index-shards")]["spec"]["template"]
    merge = sharded[("Job", "cloudsketch-index-merge")]["spec"]["template"]
    shard_args, merge_args = _args(shards["spec"]["containers"][0]), _args(merge["spec"]["containers"][0])
    host, port = split_address(shard_args["render-server"].removeprefix("dns:///"))
    render = sharded[("Service", host)]
    assert render["spec"]["clusterIP"] == "None" and port == render["spec"]["ports"][0]["port"]
    policy = sharded[("NetworkPolicy", "render")]["spec"]["ingress"][0]["from"]
    assert {
        "podSelector": {
            "matchLabels": {"app.kubernetes.io/name": shards["metadata"]["labels"]["app.kubernetes.io/name"]}
        }
    } in policy
    assert merge_args["shards"] == shard_args["out"] and float(merge_args["wait"]) > 0
    retrieval = sharded[("Deployment", "retrieval")]["spec"]["template"]["spec"]["containers"][0]
    assert merge_args["out"] == container_env(retrieval)[0]["CLOUDSKETCH_RETRIEVAL_INDEX_DIR"]
    for template in (shards, merge):  # both see the index volume where retrieval mounts it
        mounts = {m["name"]: m["mountPath"] for m in template["spec"]["containers"][0]["volumeMounts"]}
        assert mounts["index"] == "/data/index"


@pytest.mark.parametrize("name", ["cloudsketch-index-shards", "cloudsketch-index-merge"])
def test_sharded_jobs_have_resources_and_run_unprivileged(sharded, name):
    test_k8s_containers_have_resources_and_run_unprivileged(sharded, "Job", name)
    test_k8s_root_filesystems_are_read_only_with_scratch_space(sharded, "Job", name)
