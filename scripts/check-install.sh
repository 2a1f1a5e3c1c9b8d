#!/usr/bin/env bash
# Installs the library from BUILD_DIR into a temporary prefix and builds and runs a small
# project that finds it with find_package(FindAnything) (scripts/install-check/).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
BUILD_DIR=${1:-$ROOT/build}
case "$BUILD_DIR" in /*) ;; *) BUILD_DIR="$ROOT/$BUILD_DIR" ;; esac
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
cmake --install "$BUILD_DIR" --prefix "$TMP/prefix" >/dev/null
cmake -S "$ROOT/scripts/install-check" -B "$TMP/consumer" -G Ninja -DCMAKE_BUILD_TYPE=Release -DCMAKE_PREFIX_PATH="$TMP/prefix" >/dev/null
cmake --build "$TMP/consumer" >/dev/null
"$TMP/consumer/consumer"
echo "check-install: find_package(FindAnything) from $TMP/prefix builds and runs"
