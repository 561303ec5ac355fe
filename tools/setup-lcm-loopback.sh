#!/usr/bin/env bash
# Keeps LCM multicast on this host: multicast on lo, LCM's group routed to lo, a socket buffer big enough for a
# fragmented point cloud. Idempotent; changes only what is not already right. Needs root (or CAP_NET_ADMIN).
set -euo pipefail

GROUP_CIDR="${ECS_LCM_GROUP_CIDR:-239.255.76.0/24}"
PROBE_ADDR="${GROUP_CIDR%/*}"; PROBE_ADDR="${PROBE_ADDR%.*}.67"   # LCM's default group, 239.255.76.67
MIN_RMEM_BYTES=2097152

lo_has_multicast() { ip link show lo | grep -q MULTICAST; }
group_routed_to_lo() { ip route get "$PROBE_ADDR" 2>/dev/null | grep -q ' dev lo '; }
rmem_ok() { [ "$(cat /proc/sys/net/core/rmem_max)" -ge "$MIN_RMEM_BYTES" ]; }

if lo_has_multicast && group_routed_to_lo && rmem_ok; then
  echo "lcm loopback: already set (multicast on lo, $GROUP_CIDR -> lo, rmem_max=$(cat /proc/sys/net/core/rmem_max))"
  exit 0
fi

if [ "$(id -u)" -ne 0 ]; then
  cat >&2 <<MSG
lcm loopback: not set up, and changing it needs root. Run once as root (or with sudo):
  ip link set lo multicast on
  ip route replace $GROUP_CIDR dev lo
  sysctl -w net.core.rmem_max=$MIN_RMEM_BYTES
or: sudo $0
MSG
  exit 1
fi

lo_has_multicast || ip link set lo multicast on
group_routed_to_lo || ip route replace "$GROUP_CIDR" dev lo
# Only ever raise the buffer limit: another service may rely on a larger one.
rmem_ok || sysctl -q -w net.core.rmem_max="$MIN_RMEM_BYTES"

if lo_has_multicast && group_routed_to_lo && rmem_ok; then
  echo "lcm loopback: set (multicast on lo, $GROUP_CIDR -> lo, rmem_max=$(cat /proc/sys/net/core/rmem_max))"
else
  echo "lcm loopback: could not be set; check that this container may change routes and sysctls" >&2
  exit 1
fi
