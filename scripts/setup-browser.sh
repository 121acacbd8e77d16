#!/usr/bin/env bash
# Headless Chromium from Debian (chromium-headless-shell) and a font, for the test that loads
# report.html in a real browser, checks it logs no console message, and writes a screenshot.
# Installed with apt when missing; the report itself needs no browser.
set -euo pipefail
cd "$(dirname "$0")/.."
if command -v chromium-headless-shell >/dev/null || command -v chromium >/dev/null; then
  exit 0
fi
. scripts/locked-install.sh
apt_install "headless Chromium (the report's browser test)" \
  "install chromium-headless-shell; the report's browser test will fail without it" \
  chromium-headless-shell fonts-dejavu-core
