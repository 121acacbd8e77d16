#!/usr/bin/env bash
# Headless Chromium from Debian (chromium-headless-shell) and a font, for the test that loads
# report.html in a real browser, checks it logs no console error, and writes a screenshot.
# Installed with apt when missing; the report itself needs no browser.
set -euo pipefail
if command -v chromium-headless-shell >/dev/null || command -v chromium >/dev/null; then
  exit 0
fi
if ! command -v apt-get >/dev/null; then
  echo "setup: no Chromium and no apt-get: install chromium-headless-shell for the report's browser test" >&2
  exit 0
fi
sudo=""
[ "$(id -u)" -ne 0 ] && sudo="sudo"
if $sudo apt-get install -y -qq chromium-headless-shell fonts-dejavu-core >/dev/null 2>&1 \
  || { $sudo apt-get update -qq >/dev/null && $sudo apt-get install -y -qq chromium-headless-shell fonts-dejavu-core >/dev/null; }; then
  echo "setup: headless Chromium installed (the report's browser test)"
else
  echo "setup: could not install chromium-headless-shell; the report's browser test will fail" >&2
fi
