#!/usr/bin/env bash
# Installs every build and runtime dependency of sparsecast from Debian packages.
# Lavapipe with sparse residency needs Mesa >= 24.2, which Debian 12 only has in
# bookworm-backports, so that suite is added and mesa-vulkan-drivers taken from it.
# Safe to run more than once. Needs root (or sudo).
set -euo pipefail

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive

BACKPORTS=/etc/apt/sources.list.d/bookworm-backports.sources
if ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
  echo "setup: adding bookworm-backports"
  $SUDO tee "$BACKPORTS" >/dev/null <<'SRC'
Types: deb
URIs: http://deb.debian.org/debian
Suites: bookworm-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
SRC
fi

$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends \
  build-essential cmake ninja-build pkg-config git \
  libvulkan-dev vulkan-tools vulkan-validationlayers glslang-tools \
  libtbb-dev libzstd-dev zstd libopenvdb-dev libgtest-dev \
  libcli11-dev nlohmann-json3-dev libfmt-dev libpng-dev libtiff-dev zlib1g-dev \
  clang libclang-rt-14-dev >/dev/null
$SUDO apt-get install -y -qq --no-install-recommends -t bookworm-backports \
  mesa-vulkan-drivers >/dev/null

mesa_version=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers)
echo "setup: mesa-vulkan-drivers ${mesa_version}"
