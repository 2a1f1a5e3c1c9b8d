#!/usr/bin/env bash
# Installs the Debian bookworm packages FindAnything builds against.
# Idempotent and quiet: packages already present are skipped, apt-get runs
# only when something is missing. Works as root or through sudo.
set -euo pipefail

PACKAGES=(
  build-essential cmake ninja-build pkg-config
  libeigen3-dev          # rigid transforms, linear algebra
  libopencv-dev          # image I/O, image processing
  libopencv-contrib-dev  # graph-based segmentation (ximgproc)
  libtbb-dev             # parallel loops
  libembree-dev          # ray casting for the simulator (Embree 3)
  libyaml-cpp-dev        # configuration files
  libcli11-dev           # the fa command line
  libspdlog-dev libfmt-dev
  nlohmann-json3-dev
  libgtest-dev libgmock-dev
  libbenchmark-dev
  robin-map-dev          # tsl::robin_map: the O(1) block hash beside the octree
  liboctomap-dev         # OctoMap, the side-by-side baseline of fa bench integrate
  libnanoflann-dev       # k-d tree (nearest neighbours) of the semantic evaluation
  zlib1g-dev             # reads CLIP's gzip-compressed BPE merges
  libtorch-dev           # TorchScript models of the clip backend (libtorch 1.13, CPU)
  libopenblas0-pthread   # a fast BLAS for libtorch (Debian's default reference BLAS is 10x slower)
  libceres-dev           # SLAM backend: bundle adjustment and pose-graph optimisation
  libompl-dev            # exploration paths: informed RRT* (OMPL 1.5)
  chromium               # the viewer's browser tests (headless, driven by npm's playwright-core)
  libprotobuf-dev protobuf-compiler  # the Foxglove protocol's protobuf messages (.proto from npm's @foxglove/schemas)
  libboost-dev           # Boost.Beast: the operator service's HTTP and WebSocket server (Boost 1.74, as OMPL)
  libssl-dev             # the operator service's optional TLS (https / wss)
)

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
[ ${#missing[@]} -eq 0 ] && exit 0

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || { echo "install-deps: need root or sudo to install: ${missing[*]}" >&2; exit 1; }
  SUDO="sudo"
fi
echo "install-deps: installing ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
