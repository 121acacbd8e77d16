#!/usr/bin/env bash
# Offscreen rendering on CPU for suites that observe pixels: MuJoCo through EGL (MUJOCO_GL=egl,
# which the backend sets unless the environment chose) on Mesa's llvmpipe. Debian's libegl1 and
# libgl1-mesa-dri provide it; installed with apt when missing (state-only suites never render).
set -euo pipefail
cd "$(dirname "$0")/.."
if ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1' && ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1; then
  exit 0
fi
. scripts/locked-install.sh
apt_install "Mesa EGL (image observations render offscreen on CPU)" \
  "install Mesa's EGL (libEGL.so.1 and the swrast DRI driver); suites with image observations will not render" \
  libegl1 libgl1-mesa-dri
