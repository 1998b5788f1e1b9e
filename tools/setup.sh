#!/usr/bin/env bash
# Installs every build and runtime dependency of sparsecast from Debian 12 packages.
# Lavapipe with sparse residency needs Mesa >= 24.2, which Debian 12 has only in
# bookworm-backports, so that suite is added and mesa-vulkan-drivers is taken from it.
# Idempotent: when everything is already there it returns without touching apt.
# Needs root or sudo.
set -euo pipefail

PACKAGES=(
  build-essential cmake ninja-build pkg-config git
  libvulkan-dev vulkan-tools vulkan-validationlayers glslang-tools
  libtbb-dev libzstd-dev zstd libopenvdb-dev libboost-iostreams-dev libgtest-dev
  libcli11-dev nlohmann-json3-dev libfmt-dev libpng-dev libtiff-dev libpugixml-dev zlib1g-dev
  libblosc-dev libisal-dev libcurl4-openssl-dev libopenmpi-dev openmpi-bin
  python3-numpy python3-tifffile python3-zarr python3-nibabel
  python3-dev pybind11-dev python3-pybind11 python3-pytest python3-dask python3-yaml
  clang libclang-rt-14-dev
  libglfw3-dev libimgui-dev libx11-dev xvfb xauth xdotool x11-apps imagemagick
  libavcodec-dev libavformat-dev libswscale-dev libavutil-dev ffmpeg
)
# tools/setup.sh --peers also installs what tools/bench_peers.sh compares against: VTK 9.1 for
# Debian's Python, and Xvfb for its OpenGL mapper on llvmpipe.
if [ "${1:-}" = "--peers" ]; then PACKAGES+=(python3-vtk9); fi
MIN_MESA=24.2

mesa_ok() {
  local v
  v=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null) || return 1
  dpkg --compare-versions "$v" ge "$MIN_MESA"
}

all_installed() {
  local p
  for p in "${PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || return 1
  done
  mesa_ok
}

if all_installed; then
  echo "setup: all dependencies present (mesa-vulkan-drivers $(dpkg-query -W -f='${Version}' mesa-vulkan-drivers))"
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive

if ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
  echo "setup: adding the bookworm-backports suite (for Mesa >= $MIN_MESA)"
  $SUDO tee /etc/apt/sources.list.d/bookworm-backports.sources >/dev/null <<'SRC'
Types: deb
URIs: http://deb.debian.org/debian
Suites: bookworm-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
SRC
fi

echo "setup: installing build dependencies"
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${PACKAGES[@]}" >/dev/null
echo "setup: installing mesa-vulkan-drivers (lavapipe) from bookworm-backports"
$SUDO apt-get install -y -qq --no-install-recommends -t bookworm-backports \
  mesa-vulkan-drivers libvulkan1 >/dev/null

if ! mesa_ok; then
  echo "setup: error: mesa-vulkan-drivers >= $MIN_MESA is required for sparse residency" >&2
  exit 1
fi
echo "setup: done (mesa-vulkan-drivers $(dpkg-query -W -f='${Version}' mesa-vulkan-drivers))"
