#!/usr/bin/env bash
# Installs what ds4d needs to build and test on Debian 12, skipping what is already present:
# Debian packages (apt-get as root, or through sudo), then the Python test peers into
# project-local virtual environments made from Debian's python3: .venv (h5py, numpy, and the
# learning stack the Python package is tested against: torch, robomimic, gymnasium, ray) and
# .venv-dds (cyclonedds for the ROS 2 peer test). rospy uses Debian's python3 directly.
set -euo pipefail
cd "$(dirname "$0")/.."

# build: a C toolchain and linker for Rust, pkg-config for -sys crates
packages=(build-essential pkg-config)
# build: robomimic datasets (hdf5-metno on the system libhdf5)
packages+=(libhdf5-dev)
# build, features gamepad (gilrs) and spacemouse (hidapi): libudev
packages+=(libudev-dev)
# build, feature ros1 (roslibrust's HTTP client links OpenSSL)
packages+=(libssl-dev)
# tests: the ROS 1 peers (roscore and rospy with the message packages, on Debian's python3)
packages+=(ros-core python3-rospy ros-std-msgs ros-geometry-msgs ros-sensor-msgs ros-tf2-msgs
           python3-std-msgs python3-geometry-msgs python3-sensor-msgs python3-tf2-msgs)
# tests: a private network namespace for the DDS test (unshare, ip), Python venvs for the peers
packages+=(util-linux iproute2 python3 python3-venv)
# the renderer without a GPU: Mesa's lavapipe (Vulkan) and the loader
packages+=(mesa-vulkan-drivers libvulkan1)
# dataset export --video h264 (ffmpeg's libx264 and mp4 muxer; ffprobe in the tests) and the
# FFmpeg libraries LeRobot's video decoder (torchcodec) loads
packages+=(ffmpeg)
# the phone / VR input's tests and `ds4d bench web`: a real browser (headless, driven over the
# DevTools protocol) loading the WebXR page
packages+=(chromium)
# the operator-window test: a virtual X server, and the X11 libraries winit's backend loads
packages+=(xvfb libx11-6 libxcursor1 libxrandr2 libxi6 libxkbcommon-x11-0)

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

# Python peers for the tests and the learning stack, pinned in tests/python/requirements*.txt
# (robomimic with --no-deps: its egl_probe dependency does not build); installed once, reused
requirements=(tests/python/requirements.txt tests/python/requirements-nodeps.txt)
stamp=.venv/.requirements-installed
# Measured on a fresh Debian 12 machine: .venv ends at 8.7 GB and pip holds 4.4 GB of downloads
# while it installs. pip runs without its cache (which would keep a second copy of every wheel)
# and with its temporary files on this disk rather than /tmp; a disk with too little room is
# refused before anything is fetched, not found full halfway through a download.
need_mb=14000
if [ ! -f "$stamp" ] || ! cat "${requirements[@]}" | cmp -s - "$stamp"; then
    free_mb=$(( $(df -Pk . | awk 'NR == 2 {print $4}') / 1024 ))
    if [ ! -d .venv/lib ] && [ "$free_mb" -lt "$need_mb" ]; then
        echo "error: installing the Python packages into $PWD/.venv needs about $need_mb MB" \
             "free on this disk; $free_mb MB are (df -h $PWD)" >&2
        exit 1
    fi
    echo "installing Python packages into .venv (torch and robomimic among them: several GB, once)" >&2
    [ -x .venv/bin/python ] || /usr/bin/python3 -m venv .venv
    mkdir -p .venv/tmp
    pip=(env TMPDIR="$PWD/.venv/tmp" .venv/bin/python -m pip install -q --disable-pip-version-check
         --no-cache-dir)
    "${pip[@]}" -r "${requirements[0]}"
    "${pip[@]}" --no-deps -r "${requirements[1]}"
    rm -rf .venv/tmp
    cat "${requirements[@]}" > "$stamp"
fi

# tests: Cyclone DDS for Python (PyPI) in a venv of Debian's python3; rospy never uses it
requirements=tests/peers/requirements-dds.txt
stamp=.venv-dds/.installed
if [ ! -f "$stamp" ] || ! cmp -s "$requirements" "$stamp"; then
    echo "installing Python packages into .venv-dds: $(grep -v '^#' "$requirements" | xargs)" >&2
    /usr/bin/python3 -m venv .venv-dds
    .venv-dds/bin/pip install -q --disable-pip-version-check --no-cache-dir -r "$requirements"
    cp "$requirements" "$stamp"
fi
