#!/usr/bin/env bash
# Installs what DexDiff Studio needs, idempotently: the MuJoCo 3.17.0 runtime from the PyPI
# wheel (into .deps/venv, linked as .deps/mujoco/lib/libmujoco.so for mujoco-rs), the Python
# packages the interop tests use, and the Debian packages for headless rendering and GUI checks.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
deps="$root/.deps"
mkdir -p "$deps"

# Mesa EGL for MuJoCo's offscreen renderer; Vulkan (lavapipe) for the studio's wgpu renderer;
# Xvfb for the window under a virtual display.
apt_pkgs=(libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libglx-mesa0 libgles2 mesa-vulkan-drivers libvulkan1 libxkbcommon-x11-0 libx11-xcb1 libxcursor1 libxi6 libxrandr2 xvfb xauth)
missing=()
for p in "${apt_pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
fi

# Python venv with the MuJoCo wheel (the runtime library and headers) and pyarrow (interop tests).
py="$deps/venv/bin/python"
[ -x "$py" ] || python3 -m venv "$deps/venv"
if ! "$py" - <<'PY' 2>/dev/null
import sys, mujoco, pyarrow
sys.exit(0 if mujoco.__version__ == "3.17.0" else 1)
PY
then
  echo "setup: installing mujoco==3.17.0 and pyarrow into .deps/venv"
  "$py" -m pip install -q --disable-pip-version-check "mujoco==3.17.0" "pyarrow==21.0.0"
fi

mjdir=$("$py" -c 'import mujoco, os; print(os.path.dirname(mujoco.__file__))')
mkdir -p "$deps/mujoco/lib"
ln -sf "$mjdir/libmujoco.so.3.17.0" "$deps/mujoco/lib/libmujoco.so.3.17.0"
ln -sf "$mjdir/libmujoco.so.3.17.0" "$deps/mujoco/lib/libmujoco.so"
ln -sfn "$mjdir/include" "$deps/mujoco/include"
