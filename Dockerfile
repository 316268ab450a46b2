# pa10-servo in one container: dashboard + REST API on :8000, viser live view on :8080, runs kept
# in the volume /data. Build and run (README.md, "Docker"; or `docker compose up`, compose.yaml):
#   docker build -t pa10-servo .                 podman/buildah: add --format docker (health check)
#   docker run --rm -p 127.0.0.1:8000:8000 -p 127.0.0.1:8080:8080 -v pa10-data:/data pa10-servo
# Build arguments: EXTRAS=cluster adds Ray, for an image that also runs as a Ray head or worker
# (`ray start ... --block` as the command; compose.cluster.yaml: a head, workers and the server).
# Behind a TLS-intercepting proxy, hand pip the CA bundle to trust as a build secret:
#   docker build --secret id=ca,src=/etc/ssl/certs/ca-certificates.crt -t pa10-servo .
ARG PYTHON_IMAGE=python:3.11-slim-bookworm

# ---- builder: the venv /opt/venv from wheels only (no compiler), the versions of constraints.txt --
FROM ${PYTHON_IMAGE} AS builder

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_ONLY_BINARY=:all:

WORKDIR /src

# binutils (builder only) strips the debug symbols some wheels ship (zstandard, kiwisolver,
# fontTools: 46 MB). Unpinned on purpose: Debian's security updates replace pinned versions.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends binutils \
    && rm -rf /var/lib/apt/lists/*

# The server's dependencies first, alone, so that this layer stays cached while the code changes.
COPY requirements.txt constraints.txt ./
RUN --mount=type=secret,id=ca,target=/run/secrets/ca \
    if [ -s /run/secrets/ca ]; then export PIP_CERT=/run/secrets/ca; fi \
    && python3 -m venv /opt/venv \
    && /opt/venv/bin/pip install --quiet --requirement requirements.txt

# The project as a wheel (not editable), with the optional extras. The venv keeps no pip and
# none of its libraries' test suites (24 MB).
ARG EXTRAS=""
COPY pyproject.toml README.md LICENSE ./
COPY models/pa10/LICENSE models/pa10/LICENSE
COPY core core
COPY server server
RUN --mount=type=secret,id=ca,target=/run/secrets/ca \
    if [ -s /run/secrets/ca ]; then export PIP_CERT=/run/secrets/ca; fi \
    && /opt/venv/bin/pip install --quiet --constraint constraints.txt ".${EXTRAS:+[$EXTRAS]}" \
    && /opt/venv/bin/pip uninstall --quiet --yes pip setuptools \
    && rm -rf /opt/venv/lib/python3*/site-packages/numpy/tests \
        /opt/venv/lib/python3*/site-packages/numpy/*/tests \
        /opt/venv/lib/python3*/site-packages/matplotlib/tests

# Strip the shared objects that still carry symbols, except those whose RPATH a wheel repair
# tool rewrote (strip can break those), then load every compiled module once.
RUN find /opt/venv -name '*.so*' -type f -exec sh -c 'for so; do \
        readelf --section-headers "$so" 2>/dev/null | grep -q "\.symtab" || continue; \
        readelf --dynamic "$so" | grep -q "R\(UN\)\?PATH" && continue; \
        strip --strip-unneeded "$so"; \
    done' sh {} + \
    && /opt/venv/bin/python -c "import cv2, fontTools.misc.bezierTools, kiwisolver, matplotlib.pyplot, mujoco, numpy, PIL.Image, zstandard"

# ---- runtime: the base image, the GL libraries, the venv, the MJCF models and the web page -------
FROM ${PYTHON_IMAGE} AS runtime

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1

# GL libraries for MuJoCo's offscreen rendering: the script `make setup` runs, same argument.
# The user pa10 (uid 10001) with a HOME any uid may write (1777, like /tmp): `docker run --user
# "$(id -u):$(id -g)"` (README.md, "Docker") keeps HOME=/home/pa10, and Ray writes its token
# there (~/.ray) when the server starts a local Ray instance; a HOME only uid 10001 could write
# made every such study fail at once ("Failed to create /home/pa10/.ray: Permission denied").
COPY scripts/install-system-deps.sh /tmp/install-system-deps.sh
RUN bash /tmp/install-system-deps.sh runtime \
    && apt-get clean \
    && rm -rf /var/lib/apt/lists/* /tmp/install-system-deps.sh \
    && groupadd --gid 10001 pa10 \
    && useradd --create-home --uid 10001 --gid 10001 --shell /usr/sbin/nologin pa10 \
    && chmod 1777 /home/pa10 \
    && mkdir -p /data \
    && chown 10001:10001 /data

COPY --from=builder /opt/venv /opt/venv
COPY models /app/models
COPY web /app/web
WORKDIR /app

# RAY_USAGE_STATS_ENABLED=0: `ray start` (the cluster image) would otherwise report usage to
# Ray's developers without asking, since a container is not an interactive terminal.
# Inside the container only, bind every interface: the published ports decide who can connect
# (publish on 127.0.0.1 as above), hence --allow-remote-without-token below. PA10_SERVO_TOKEN
# (docker run -e) guards the REST API's changes; the live view on 8080 has no authentication,
# so never publish 8080 beyond 127.0.0.1. The installed package finds its MJCF models and web
# page through PA10_SERVO_MODELS_DIR and PA10_SERVO_WEB_DIR.
ENV PATH=/opt/venv/bin:$PATH \
    HOME=/home/pa10 \
    PA10_SERVO_HOST=0.0.0.0 \
    PA10_SERVO_PORT=8000 \
    PA10_SERVO_VIEW_HOST=0.0.0.0 \
    PA10_SERVO_VIEW_PORT=8080 \
    PA10_SERVO_DATA=/data \
    PA10_SERVO_MODELS_DIR=/app/models \
    PA10_SERVO_WEB_DIR=/app/web \
    RAY_USAGE_STATS_ENABLED=0

USER 10001:10001
VOLUME ["/data"]
# The server's ports. A Ray node of the cluster image uses more (6379 GCS, 10001 Ray Client and
# ports it picks): containers on one network reach each other on all of them
# (compose.cluster.yaml); Ray nodes on several machines run with --network host (README.md).
EXPOSE 8000 8080

# Kept by Docker; podman and buildah keep it only when building with --format docker.
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:' + os.environ.get('PA10_SERVO_PORT', '8000') + '/api/health', timeout=4)"]

CMD ["pa10-servo", "serve", "--allow-remote-without-token"]
