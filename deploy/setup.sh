#!/usr/bin/env bash
# Installs every Debian 12 package hilumi needs and builds it into build/.
# Idempotent and non-interactive; run as root (or with sudo available).
#   ./deploy/setup.sh            install + configure + build
#   HILUMI_SKIP_APT=1 ./deploy/setup.sh   build only
set -euo pipefail
cd "$(dirname "$0")/.."

as_root() { if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi; }

packages=$(grep -v '^\s*#' deploy/packages.txt | grep -v '^\s*$' | tr '\n' ' ')
if [ "${HILUMI_SKIP_APT:-0}" != 1 ]; then
  missing=""
  for p in $packages; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
  done
  if [ -n "$missing" ]; then
    echo "==> installing:$missing"
    export DEBIAN_FRONTEND=noninteractive
    as_root apt-get update -q
    as_root apt-get install -y -q --no-install-recommends $missing
  else
    echo "==> all $(echo $packages | wc -w) Debian packages already installed"
  fi
fi

# DDS sockets ask for 4 MiB buffers (ParticipantOptions::socket_buffer_bytes,
# docs/performance.md); the kernel silently caps them at these limits, whose
# default (208 KiB) drops fragments of large samples in bursts.
want=$((4 * 1024 * 1024))
for key in net.core.rmem_max net.core.wmem_max; do
  have=$(sysctl -n "$key" 2>/dev/null || echo 0)
  if [ "$have" -lt "$want" ]; then
    if as_root sysctl -q -w "$key=$want" 2>/dev/null; then
      echo "==> raised $key from $have to $want bytes (until reboot)"
    else
      echo "==> warning: $key is $have bytes and cannot be raised here; large DDS samples may be dropped in bursts" >&2
    fi
  fi
done

echo "==> configuring build/ (preset dev)"
cmake --preset dev >/dev/null
echo "==> building (this takes a few minutes on 2 cores the first time)"
cmake --build build
echo "==> built build/hilumi"
