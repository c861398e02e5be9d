#!/usr/bin/env bash
# Installs quilt's build and test dependencies from Debian 12 packages (run as root or with sudo).
set -euo pipefail
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
PACKAGES=(
  build-essential cmake ninja-build pkg-config
  libeigen3-dev libsuitesparse-dev libmetis-dev libspectra-dev
  libbullet-dev libbullet-extras-dev libassimp-dev
  libtoml11-dev libcli11-dev libgtest-dev libgmock-dev libbenchmark-dev
  libegl-dev libgl-dev libegl-mesa0 libgl1-mesa-dri libpng-dev
  libopenblas0-openmp  # CHOLMOD's supernodal kernels on OpenBLAS, not reference BLAS
  ffmpeg gnuplot-nox tetgen
  clang libclang-rt-14-dev  # the libFuzzer targets (cmake --preset fuzz)
)
missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing: ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
