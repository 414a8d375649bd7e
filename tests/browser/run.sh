#!/usr/bin/env bash
# mneu view in a real browser (tests/browser/test_view.py): installs Debian's chromium and chromedriver
# when missing (tools/setup.sh), then runs the checks against the built CLI.
# Usage: tests/browser/run.sh [build/bin/mneu]
set -euo pipefail
cd "$(dirname "$0")/../.."
bash tools/setup.sh chromium chromium-driver
python3 tests/browser/test_view.py --mneu "${1:-build/bin/mneu}"
# and the demo's report (a toy demo: about 30 s more)
python3 tests/browser/test_view.py --mneu "${1:-build/bin/mneu}" --demo
