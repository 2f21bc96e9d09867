#!/usr/bin/env bash
# Installs the Debian packages the SocketCAN micro-VM needs (hil/vm/, tests/vm/).
# Idempotent and quiet: when everything is installed and the apt lists are fresh
# (hil/vm/kernel.py resolves and downloads the kernel package through them), it only
# queries dpkg. Usage: bash tools/ci_apt.sh   (as root, or with sudo available)
set -euo pipefail

PKGS=(qemu-system-x86 busybox-static cpio kmod can-utils)
MAX_LIST_AGE_MIN=360   # refresh apt lists older than this (kernel versions move on)

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    SUDO="sudo"
fi
export DEBIAN_FRONTEND=noninteractive

missing=()
for p in "${PKGS[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
        missing+=("$p")
    fi
done

# our own stamp (apt keeps the servers' dates on its list files), in the VM cache
STAMP="${ACLAMT_VM_CACHE:-$HOME/.cache/aclamt-vm}/apt-update.stamp"
lists_fresh() {
    [ -n "$(find "$STAMP" -mmin -"$MAX_LIST_AGE_MIN" -print 2>/dev/null)" ] \
        && apt-cache depends linux-image-amd64 2>/dev/null | grep -q 'Depends: linux-image-'
}

if [ ${#missing[@]} -gt 0 ] || ! lists_fresh; then
    $SUDO apt-get update -qq
    mkdir -p "$(dirname "$STAMP")" && touch "$STAMP"
fi
if [ ${#missing[@]} -gt 0 ]; then
    echo "ci_apt.sh: installing ${missing[*]}"
    $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
