#!/usr/bin/env bash
# Build the image and use it as a person would: start it with a named volume, wait until its
# health check passes, run a short vision-mode run over REST, export the run's CSV (with
# EXTRAS=cluster: run a two-run study on the ray backend too), restart
# the container and find the run again, check that a host directory it may not write is
# refused with the fix, then stop and remove what it started (the image stays).
#
# Usage: scripts/container-smoke.sh            (docker if its daemon answers, else podman)
# Environment:
#   ENGINE=docker|podman  the engine; ENGINE_FLAGS: its global flags (e.g. podman --root DIR)
#   BUILD_FLAGS, RUN_FLAGS  extra flags for `build` / `run` (podman always builds --format docker)
#   CA_BUNDLE=FILE       handed to the build as the secret `ca` (behind a TLS-intercepting proxy)
#   EXTRAS=cluster       build argument: add Ray to the image
#   IMAGE (pa10-servo:smoke), PORT (18000), HEALTH_TIMEOUT_S (300), KEEP_IMAGE (1)
# Not part of `make test`: it needs a container engine, the registries, and minutes of CPU.
set -euo pipefail
cd "$(dirname "$0")/.."

IMAGE=${IMAGE:-pa10-servo:smoke}
PORT=${PORT:-18000}
HEALTH_TIMEOUT_S=${HEALTH_TIMEOUT_S:-300}
KEEP_IMAGE=${KEEP_IMAGE:-1}
TOKEN="smoke-$RANDOM$RANDOM"
NAME="pa10-smoke-$$"
VOLUME="pa10-smoke-data-$$"
URL="http://127.0.0.1:$PORT"
WORK=$(mktemp -d)

if [ -z "${ENGINE:-}" ]; then
  if command -v docker >/dev/null 2>&1 && docker info >/dev/null 2>&1; then ENGINE=docker
  elif command -v podman >/dev/null 2>&1; then ENGINE=podman
  else echo "container-smoke: neither a docker daemon nor podman found" >&2; exit 2
  fi
fi
read -r -a engine_flags <<<"${ENGINE_FLAGS:-}"
read -r -a build_flags <<<"${BUILD_FLAGS:-}"
read -r -a run_flags <<<"${RUN_FLAGS:-}"
e() { "$ENGINE" "${engine_flags[@]}" "$@"; }
now_ms() { echo $(( $(date +%s%N) / 1000000 )); }
T0=$(now_ms)
say() { local t=$(( $(now_ms) - T0 )); printf '[%4d.%ds] %s\n' $((t / 1000)) $((t % 1000 / 100)) "$*"; }

cleanup() {
  e rm -f "$NAME" >/dev/null 2>&1 || true
  e rm -f "$NAME-ro" >/dev/null 2>&1 || true
  e volume rm -f "$VOLUME" >/dev/null 2>&1 || true
  if [ "$KEEP_IMAGE" != 1 ]; then e rmi -f "$IMAGE" >/dev/null 2>&1 || true; fi
  rm -rf "$WORK"
}
trap cleanup EXIT

api() {  # api METHOD PATH [JSON] -> body on stdout; fails on an HTTP error
  local method=$1 path=$2 body=${3:-}
  local args=(--silent --show-error --fail-with-body --max-time 30 -X "$method"
    -H "Authorization: Bearer $TOKEN")
  if [ -n "$body" ]; then args+=(-H "Content-Type: application/json" --data "$body"); fi
  curl "${args[@]}" "$URL$path"
}
field() { python3 -c "import json, sys; print(json.load(sys.stdin)$1)"; }

healthy() {  # the engine's own verdict of the image's HEALTHCHECK
  if [ "$ENGINE" = podman ]; then
    e healthcheck run "$NAME" >/dev/null 2>&1
  else
    [ "$(e inspect --format '{{.State.Health.Status}}' "$NAME" 2>/dev/null)" = healthy ]
  fi
}
wait_healthy() {
  local start; start=$(now_ms)
  while ! healthy; do
    if [ "$(e inspect --format '{{.State.Running}}' "$NAME" 2>/dev/null)" != true ]; then
      e logs "$NAME" >&2 || true
      echo "container-smoke: the container stopped" >&2; exit 1
    fi
    if [ $(( $(now_ms) - start )) -gt $(( HEALTH_TIMEOUT_S * 1000 )) ]; then
      e logs "$NAME" >&2 || true
      echo "container-smoke: not healthy after ${HEALTH_TIMEOUT_S} s" >&2; exit 1
    fi
    sleep 1
  done
  echo "$(( $(now_ms) - start ))"
}

# 1. Build.
flags=(--tag "$IMAGE")
if [ "$ENGINE" = podman ]; then flags+=(--format docker); fi  # else HEALTHCHECK is dropped
if [ -n "${CA_BUNDLE:-}" ]; then flags+=(--secret "id=ca,src=$CA_BUNDLE"); fi
if [ -n "${EXTRAS:-}" ]; then flags+=(--build-arg "EXTRAS=$EXTRAS"); fi
say "building $IMAGE with $ENGINE"
start=$(now_ms)
e build "${flags[@]}" "${build_flags[@]}" . >"$WORK/build.log" 2>&1 || { cat "$WORK/build.log" >&2; exit 1; }
build_s=$(( ($(now_ms) - start) / 1000 ))
size=$(e image inspect --format '{{.Size}}' "$IMAGE")
say "built in ${build_s} s; image size $(( size / 1000000 )) MB"
e image inspect --format '{{json .Config.Healthcheck}}' "$IMAGE" | grep -q /api/health \
  || { echo "container-smoke: the image has no HEALTHCHECK" >&2; exit 1; }

# 2. Start with a named volume and a token; wait for the health check.
e volume create "$VOLUME" >/dev/null
e run -d --name "$NAME" "${run_flags[@]}" -p "127.0.0.1:$PORT:8000" -v "$VOLUME:/data" \
  -e "PA10_SERVO_TOKEN=$TOKEN" "$IMAGE" >/dev/null
ms=$(wait_healthy)
say "started $NAME; healthy after $ms ms"
uid=$(e exec "$NAME" id -u)
say "runs as uid $uid; $(e exec "$NAME" python -c 'from server.versions import software_versions as v; print(v())')"

# 3. A short vision-mode run over REST, then its CSV.
code=$(curl -s -o /dev/null -w '%{http_code}' -X POST "$URL/api/runs" -H "Content-Type: application/json" \
  --data '{"preset": "case3"}')
[ "$code" = 401 ] || { echo "container-smoke: a change without the token got $code, not 401" >&2; exit 1; }
run=$(api POST /api/runs '{"preset": "case3", "overrides": {"feature_source": "vision", "pace": "fast", "duration_s": 4}}')
id=$(field "['id']" <<<"$run")
say "run $id queued (case3, vision, fast, 4 s)"
for _ in $(seq 1 300); do
  status=$(api GET "/api/runs/$id" | field "['status']")
  case $status in finished|stopped|failed|interrupted) break ;; esac
  sleep 1
done
[ "$status" = finished ] || { api GET "/api/runs/$id" >&2; echo "container-smoke: run $status" >&2; exit 1; }
final=$(api GET "/api/runs/$id" | field "['summary']['final_error_px']")
say "run $status, final image error $final px"
api GET "/api/runs/$id/export?format=csv" >"$WORK/run.csv"
rows=$(( $(wc -l <"$WORK/run.csv") - 1 ))
header=$(head -c 120 "$WORK/run.csv")
if ! { [ "$rows" -ge 100 ] && [[ $header == k,t_s,* ]]; }; then
  echo "container-smoke: bad CSV ($rows rows): $header" >&2; exit 1
fi
say "CSV: $rows rows, columns $header..."
if curl -s "$URL/docs" | grep -Eqi 'https?://'; then
  echo "container-smoke: /docs names an outside URL" >&2; exit 1
fi
say "/docs refers to no outside URL"

# 3b. The cluster image: a study of two short projection runs on the ray backend (a Ray
# instance the server starts inside the container) finishes, both runs stored.
if [ "${EXTRAS:-}" = cluster ]; then
  spec='{"name": "smoke-ray", "backend": "ray", "grid": {"gain": [0.05, 0.1]},
    "base": {"preset": "case3", "overrides": {"feature_source": "projection", "duration_s": 2}}}'
  sid=$(api POST /api/studies "$spec" | field "['id']")
  start=$(now_ms)
  for _ in $(seq 1 300); do
    status=$(api GET "/api/studies/$sid" | field "['status']")
    case $status in queued|running) sleep 1 ;; *) break ;; esac
  done
  done_runs=$(api GET "/api/studies/$sid" | field "['progress']['finished']")
  if ! { [ "$status" = finished ] && [ "$done_runs" = 2 ]; }; then
    api GET "/api/studies/$sid" >&2; echo "container-smoke: ray study $status" >&2; exit 1
  fi
  say "ray study: $done_runs runs finished in $(( $(now_ms) - start )) ms (Ray started inside)"
fi

# 4. Restart: the run and its samples are still there.
e restart "$NAME" >/dev/null
ms=$(wait_healthy)
say "restarted; healthy after $ms ms"
again=$(api GET "/api/runs/$id" | field "['status']")
rows_again=$(( $(api GET "/api/runs/$id/export?format=csv" | wc -l) - 1 ))
if ! { [ "$again" = finished ] && [ "$rows_again" = "$rows" ]; }; then
  echo "container-smoke: after the restart: $again, $rows_again rows" >&2; exit 1
fi
say "after the restart: run $id $again, $rows_again rows"

# 5. A host directory the container's user may not write: a clean refusal that names the fix.
mkdir -p "$WORK/hostdir" && chmod 755 "$WORK/hostdir"
set +e
e run --name "$NAME-ro" "${run_flags[@]}" -v "$WORK/hostdir:/data" "$IMAGE" >"$WORK/ro.log" 2>&1
ro=$?
set -e
if ! { [ "$ro" = 2 ] && grep -q "chown" "$WORK/ro.log"; }; then
  cat "$WORK/ro.log" >&2; echo "container-smoke: an unwritable /data gave exit $ro" >&2; exit 1
fi
say "an unwritable bind mount: exit $ro, $(grep -o 'cannot store runs[^:]*' "$WORK/ro.log")"

# 6. Stop.
e stop "$NAME" >/dev/null
say "stopped; container-smoke passed"
