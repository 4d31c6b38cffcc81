#!/usr/bin/env bash
# Installs the Debian 12 packages ds4d needs to build and test, skipping those already present.
# Runs apt-get as root, or through sudo when started as a normal user.
set -euo pipefail

# build: a C toolchain and linker for Rust, pkg-config for -sys crates
packages=(build-essential pkg-config)

missing=()
for p in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
    exit 0
fi
echo "installing Debian packages: ${missing[*]}" >&2
if [ "$(id -u)" -eq 0 ]; then sudo=(); else sudo=(sudo); fi
"${sudo[@]}" apt-get update -qq
DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
