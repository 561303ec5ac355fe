#!/usr/bin/env bash
# libfranka 0.9.2 for the bridge's franka backend: a system libfranka when CMake finds one (what a robot PC with
# Franka's packages has), otherwise the vendored source (third_party/libfranka/) built and installed into
# BUILD_DIR/libfranka. The source is extracted to BUILD_DIR/libfranka-src either way: the backend's tests use its
# protocol headers. Prints the Franka_DIR to configure the bridge with; does nothing that is already done.
# ECS_VENDORED_LIBFRANKA=1 skips the system's.
#   tools/build-libfranka.sh BUILD_DIR
set -euo pipefail

build=$(mkdir -p "${1:?usage: build-libfranka.sh BUILD_DIR}" && cd "$1" && pwd)
here=$(cd "$(dirname "$0")/.." && pwd)
archive=$here/third_party/libfranka/libfranka-0.9.2+common-e6aa0fc-src.tar.gz
prefix=$build/libfranka
src=$build/libfranka-src

if [ ! -f "$src/.extracted" ] || [ "$archive" -nt "$src/.extracted" ]; then
  rm -rf "$src" "$prefix"
  mkdir -p "$src"
  tar -xzf "$archive" -C "$src" --strip-components=1
  touch "$src/.extracted"
fi

probe=$(mktemp -d)
trap 'rm -rf "$probe"' EXIT
cat > "$probe/CMakeLists.txt" <<'CMAKE'
cmake_minimum_required(VERSION 3.16)
project(probe LANGUAGES CXX)
find_package(Franka 0.9 QUIET)
if(Franka_FOUND AND Franka_VERSION VERSION_LESS 0.10)
  file(WRITE "${CMAKE_BINARY_DIR}/franka_dir" "${Franka_DIR}")
endif()
CMAKE
if [ -z "${ECS_VENDORED_LIBFRANKA:-}" ] && cmake -S "$probe" -B "$probe/b" >/dev/null 2>&1 && [ -f "$probe/b/franka_dir" ]; then
  echo "libfranka: the system's, $(cat "$probe/b/franka_dir")" >&2
  cat "$probe/b/franka_dir"
  exit 0
fi

if [ ! -f "$prefix/.built" ]; then
  echo "libfranka: building the vendored 0.9.2 into $prefix" >&2
  cmake -Wno-dev -Wno-deprecated -S "$src" -B "$src/build" -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTS=OFF \
        -DBUILD_EXAMPLES=OFF -DCMAKE_INSTALL_PREFIX="$prefix" >/dev/null
  cmake --build "$src/build" -j 2 >/dev/null
  cmake --install "$src/build" >/dev/null
  touch "$prefix/.built"
fi
echo "$prefix/lib/cmake/Franka"
