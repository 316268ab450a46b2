# pa10-servo demo in one container: dashboard + REST API on :8000, viser live view on :8080,
# runs stored in the volume /data. Build: docker build -t pa10-servo .
# Run:   docker run --rm -p 127.0.0.1:8000:8000 -p 127.0.0.1:8080:8080 -v pa10-data:/data pa10-servo
FROM python:3.11-slim-bookworm

SHELL ["/bin/bash", "-o", "pipefail", "-c"]

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app

# `make` runs the setup below, as on a workstation; it is all the README asks for besides Python.
# Unpinned on purpose: Debian's security updates replace pinned versions and break the build.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends make \
    && rm -rf /var/lib/apt/lists/*

# GL libraries for MuJoCo's offscreen rendering: the same script, same argument, `make setup` runs
# (done first, alone, so this layer stays cached while the code changes).
COPY scripts/install-system-deps.sh scripts/install-system-deps.sh
RUN bash scripts/install-system-deps.sh runtime \
    && rm -rf /var/lib/apt/lists/*

# The project, installed by the Makefile's own setup target (venv /app/.venv, editable install).
COPY . .
RUN make setup \
    && groupadd --gid 10001 pa10 \
    && useradd --create-home --uid 10001 --gid 10001 --shell /usr/sbin/nologin pa10 \
    && mkdir -p /data \
    && chown 10001:10001 /data

# Inside the container only, bind every interface: the published ports decide who can connect
# (publish on 127.0.0.1 as above), hence --allow-remote-without-token below. PA10_SERVO_TOKEN
# (docker run -e) guards the REST API's changes; the live view on 8080 has no authentication,
# so never publish 8080 beyond 127.0.0.1.
ENV PATH=/app/.venv/bin:$PATH \
    HOME=/home/pa10 \
    PA10_SERVO_HOST=0.0.0.0 \
    PA10_SERVO_PORT=8000 \
    PA10_SERVO_VIEW_HOST=0.0.0.0 \
    PA10_SERVO_VIEW_PORT=8080 \
    PA10_SERVO_DATA=/data

USER 10001:10001
VOLUME ["/data"]
EXPOSE 8000 8080

HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:' + os.environ.get('PA10_SERVO_PORT', '8000') + '/api/health', timeout=4)"]

CMD ["pa10-servo", "serve", "--allow-remote-without-token"]
