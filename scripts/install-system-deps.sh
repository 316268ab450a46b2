#!/usr/bin/env bash
# Install the Debian packages pa10-servo needs, when they are missing.
#   runtime: GL libraries for MuJoCo's offscreen rendering (EGL on Mesa, OSMesa fallback)
#   test:    runtime + Debian's Chromium for the browser tests
# Usage: scripts/install-system-deps.sh [runtime|test]
# Without root it only reports what is missing.
set -euo pipefail
what=${1:-runtime}
runtime_pkgs=(libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libgbm1 libosmesa6)
test_pkgs=(chromium fonts-dejavu-core)
pkgs=("${runtime_pkgs[@]}")
if [ "$what" = "test" ]; then pkgs+=("${test_pkgs[@]}"); fi
command -v dpkg-query >/dev/null 2>&1 || { echo "install-system-deps: not a Debian system, skipping"; exit 0; }
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -ne 0 ]; then
  echo "install-system-deps: missing Debian packages (need root): ${missing[*]}" >&2
  exit 0
fi
echo "install-system-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${missing[@]}"
