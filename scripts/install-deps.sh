#!/usr/bin/env bash
# Installs what ds4d needs to build and test on Debian 12, skipping what is already present:
# Debian packages (apt-get as root, or through sudo), then the Python test peers (h5py, ...)
# into the project's own virtual environment .venv, made from Debian's python3.
set -euo pipefail
cd "$(dirname "$0")/.."

packages=(
    build-essential pkg-config # a C toolchain and linker for Rust, pkg-config for -sys crates
    libhdf5-dev                # robomimic datasets (hdf5-metno on the system libhdf5)
    python3 python3-venv       # the Python test peers' virtual environment
    mesa-vulkan-drivers libvulkan1 # the renderer without a GPU: Mesa's lavapipe (Vulkan) and the loader
    xvfb                       # the operator-window test: a virtual X server
    libx11-6 libxcursor1 libxrandr2 libxi6 libxkbcommon-x11-0 # winit's X11 backend loads these
)

missing=()
for p in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
    echo "installing Debian packages: ${missing[*]}" >&2
    if [ "$(id -u)" -eq 0 ]; then sudo=(); else sudo=(sudo); fi
    "${sudo[@]}" apt-get update -qq
    DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

# Python peers for the tests, pinned in tests/python/requirements.txt
requirements=tests/python/requirements.txt
stamp=.venv/.requirements-installed
if [ ! -f "$stamp" ] || ! cmp -s "$requirements" "$stamp"; then
    echo "installing Python test peers into .venv" >&2
    [ -x .venv/bin/python ] || /usr/bin/python3 -m venv .venv
    .venv/bin/python -m pip install -q --disable-pip-version-check -r "$requirements"
    cp "$requirements" "$stamp"
fi
