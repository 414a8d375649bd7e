#!/usr/bin/env bash
# mneu view in a real browser (tests/browser/test_view.py): installs Debian's chromium and chromedriver
# when missing, then runs the checks against the built CLI. Usage: tests/browser/run.sh [build/bin/mneu]
set -euo pipefail
cd "$(dirname "$0")/../.."
missing=()
for p in chromium chromium-driver libjs-three; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "browser tests: installing ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
python3 tests/browser/test_view.py --mneu "${1:-build/bin/mneu}"
