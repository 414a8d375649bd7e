#!/usr/bin/env bash
# Installs the Debian packages mneu builds with, and those named as arguments (tests/browser/run.sh: the
# browser). Idempotent: installs only what is missing.
set -euo pipefail
pkgs=(cmake ninja-build g++ make libeigen3-dev libtbb-dev doctest-dev libnanoflann-dev libtinyobjloader-dev
      libcli11-dev nlohmann-json3-dev libpng-dev libopenexr-dev
      libcpp-httplib-dev libjs-three pkg-config  # mneu view: its web server and three.js
      python3  # tools/check_function_length.py and the browser test
      clang libclang-rt-dev)  # clang + libclang-rt-dev: libFuzzer and sanitizers (tools/fuzz.sh)
pkgs+=("$@")
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
