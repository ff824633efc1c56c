#!/usr/bin/env bash
# Create and bring up virtual CAN interfaces (default: vcan0 for the robot bus, vcan1 for the
# test bus) on a host whose kernel has CAN. Run as root.
#
#   vcan-setup/create-vcan.sh            # vcan0 and vcan1
#   vcan-setup/create-vcan.sh vcan2 …    # other names
#
# On a kernel without CAN (CONFIG_CAN unset, as on this project's CI machines) it says so and
# exits 3: there the harness runs on its in-memory bus, and real vcan runs in a User-mode Linux
# guest: vcan-setup/vcan-vm.sh COMMAND (which calls this script where the host has vcan).
set -euo pipefail

interfaces=("$@")
[ ${#interfaces[@]} -gt 0 ] || interfaces=(vcan0 vcan1)

if ! modprobe vcan 2>/dev/null && ! grep -qw vcan /proc/modules 2>/dev/null; then
    if [ ! -d /sys/module/vcan ]; then
        echo "create-vcan: this kernel ($(uname -r)) has no vcan module (CAN support missing?)." >&2
        echo "create-vcan: use the harness's in-memory bus, or run inside a VM with CAN." >&2
        exit 3
    fi
fi

for name in "${interfaces[@]}"; do
    if ip link show "$name" >/dev/null 2>&1; then
        echo "create-vcan: $name exists"
    else
        if ! ip link add dev "$name" type vcan 2>/dev/null; then
            echo "create-vcan: 'ip link add dev $name type vcan' failed: no CAN in this kernel?" >&2
            exit 3
        fi
        echo "create-vcan: created $name"
    fi
    ip link set up "$name"
done
