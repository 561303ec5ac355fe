#!/usr/bin/env bash
# Installs the Debian packages ecs needs when they are missing; does nothing when all are there.
#   libusb-1.0-0, libgomp1  open3d's shared libraries
#   libglib2.0-0            liblcm from the lcm wheel
#   default-jdk-headless    javac/jar for the lcm-spy type jar (and java for lcm-spy itself)
#   cmake, g++, make        firmware_bridge
#   libeigen3-dev           firmware_bridge math
#   libgtest-dev            firmware_bridge tests
#   libssl-dev              firmware_bridge checks the HMAC on every target and request (OpenSSL's libcrypto)
#   libpoco-dev             firmware_bridge reads the NetFT box's configuration page (Poco Net, XML); libfranka
#   iproute2, procps        `ip` and `sysctl` for the LCM loopback set-up
#   systemd                 `systemd-analyze verify` of the robot PC's units (deploy/systemd/, tests/test_systemd.py)
set -euo pipefail

need=()
have_pkg() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q "install ok installed"; }
have_cmd() { command -v "$1" >/dev/null 2>&1; }

for pkg in libusb-1.0-0 libgomp1 libglib2.0-0 libeigen3-dev libgtest-dev libssl-dev libpoco-dev; do
  have_pkg "$pkg" || need+=("$pkg")
done
have_cmd javac && have_cmd jar || need+=(default-jdk-headless)
have_cmd cmake || need+=(cmake)
have_cmd g++ || need+=(g++)
have_cmd make || need+=(make)
have_cmd ip || need+=(iproute2)
have_cmd sysctl || need+=(procps)
have_cmd systemd-analyze || need+=(systemd)

if [ ${#need[@]} -eq 0 ]; then
  echo "system packages: all present"
  exit 0
fi
if [ "$(id -u)" -ne 0 ]; then
  echo "system packages missing: ${need[*]}" >&2
  echo "install them as root: apt-get update && apt-get install -y ${need[*]}" >&2
  exit 1
fi
echo "system packages: installing ${need[*]}"
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
echo "system packages: installed ${need[*]}"
