#!/usr/bin/env bash
# Builds hilumi if needed (installing packages first on a fresh machine) and
# runs the whole ctest suite: unit, integration and multi-process interop
# tests. Extra arguments go to ctest, e.g. ./deploy/test.sh -L unit
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -f build/build.ninja ]; then
  ./deploy/setup.sh
else
  cmake --build build
fi
cd build
ctest --output-on-failure -j2 --timeout 300 "$@"
