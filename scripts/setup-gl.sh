#!/usr/bin/env bash
# Offscreen rendering on CPU for suites that observe pixels: MuJoCo through EGL (MUJOCO_GL=egl,
# which the backend sets unless the environment chose) on Mesa's llvmpipe. Debian's libegl1 and
# libgl1-mesa-dri provide it; installed with apt when missing (state-only suites never render).
set -euo pipefail
if ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1' && ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1; then
  exit 0
fi
if ! command -v apt-get >/dev/null; then
  echo "setup: no EGL found and no apt-get: install Mesa's EGL (libEGL.so.1 and the swrast DRI driver) for image observations" >&2
  exit 0
fi
sudo=""
[ "$(id -u)" -ne 0 ] && sudo="sudo"
if $sudo apt-get install -y -qq libegl1 libgl1-mesa-dri >/dev/null; then
  echo "setup: Mesa EGL installed (image observations render offscreen on CPU)"
else
  echo "setup: could not install libegl1 libgl1-mesa-dri; suites with image observations will not render" >&2
fi
