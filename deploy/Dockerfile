# syntax=docker/dockerfile:1
# One image for every cloudsketch service: `cloudsketch serve render|retrieval|align|session`,
# and `cloudsketch index build` for the compose file's one-shot index job.
# Build from the repository root:  docker build -f deploy/Dockerfile -t cloudsketch:local .
# (deploy/Dockerfile.dockerignore keeps .venv, out/ and caches out of the build context.)

# Bookworm: the Debian release the tests run on (Mesa 22.3, which still ships OSMesa).
FROM python:3.11-slim-bookworm

# CLOUDSKETCH_LOG_FORMAT: one JSON object a log line, for a log collector (services/core/logs.py).
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    CLOUDSKETCH_LOG_FORMAT=json \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# The system libraries of scripts/setup_system.sh, less redis-server (only the tests start one;
# compose runs Redis in its own container): EGL/OSMesa for headless pyrender, libusb and libgomp
# for open3d.
RUN apt-get update \
    && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
        libegl1 libgl1 libegl-mesa0 libosmesa6 libusb-1.0-0 libgomp1 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app

# Dependencies first, in their own layer: a source change does not reinstall them. The list is
# pyproject.toml's [project] dependencies and its `scans` extra (the services read LAS/LAZ/E57
# clouds), pinned by constraints.txt as `make setup` does.
COPY pyproject.toml constraints.txt ./
RUN python -c "import tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; \
print('\n'.join(p['dependencies'] + p['optional-dependencies']['scans']))" \
        > /tmp/requirements.txt \
    && pip install -c constraints.txt -r /tmp/requirements.txt \
    && rm /tmp/requirements.txt
# PyTorch for the default descriptor (galif-cnn: index build and search), the CPU build: PyPI's
# default wheel is a CUDA build of several GB.
RUN pip install -c constraints.txt --index-url https://download.pytorch.org/whl/cpu torch
# The milvus index backend's client and Milvus Lite (pyproject.toml's milvus extra).
RUN python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['optional-dependencies']['milvus']))" \
        > /tmp/milvus.txt \
    && pip install -c constraints.txt -r /tmp/milvus.txt \
    && rm /tmp/milvus.txt

# The project itself (its dependencies are the layer above). The checks after it fail the build,
# not the first request: the console script and its plugins load, and a box renders through EGL
# on Mesa's software driver (no GPU in the build).
COPY README.md ./
COPY cloudsketch ./cloudsketch
COPY services ./services
COPY clients ./clients
COPY simulation ./simulation
COPY bench ./bench
RUN pip install -c constraints.txt --no-deps . \
    && cloudsketch --help > /dev/null \
    && python -c "import open3d, faiss, cv2, grpc_health.v1.health, laspy, lazrs, pye57; from importlib.metadata import entry_points as ep; \
from services.core.plugins import GROUPS; assert all(ep(group=g) for g in GROUPS)" \
    && python -c "import trimesh; from services.core.camera import Camera; \
from services.render.pyrender_renderer import PyrenderRenderer as R; \
from services.render.raycast_renderer import RaycastRenderer; \
assert all(r.render(trimesh.creation.box(), Camera.from_direction([1, 1, 1])).depth.max() > 0 for r in (R(platform='egl'), RaycastRenderer()))"

COPY deploy/healthcheck.py deploy/init-index.sh /app/deploy/

# An unprivileged user. The data directories exist in the image with its ownership so that a
# fresh named volume mounted there (docker-compose.yml) starts out writable by it.
RUN useradd --system --uid 10001 --create-home --home-dir /home/cloudsketch cloudsketch \
    && mkdir -p /data/models /data/index /data/credentials \
    && chown -R cloudsketch:cloudsketch /data
USER cloudsketch

# Every service serves grpc.health.v1; compose overrides the port per service.
HEALTHCHECK --interval=10s --timeout=5s --start-period=60s --retries=5 \
    CMD ["python", "/app/deploy/healthcheck.py", "127.0.0.1:50050"]

ENTRYPOINT ["cloudsketch"]
CMD ["serve", "session"]
