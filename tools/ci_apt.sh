#!/usr/bin/env bash
# Installs the Debian packages the SocketCAN micro-VM needs (hil/vm.py, tests/vm/).
# Idempotent and quiet: does nothing but a dpkg query when everything is present.
# Usage: bash tools/ci_apt.sh   (as root, or with sudo available)
set -euo pipefail

PKGS=(qemu-system-x86 busybox-static cpio kmod can-utils)

missing=()
for p in "${PKGS[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
        missing+=("$p")
    fi
done
if [ ${#missing[@]} -eq 0 ]; then
    exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    SUDO="sudo"
fi
export DEBIAN_FRONTEND=noninteractive
echo "ci_apt.sh: installing ${missing[*]}"
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
