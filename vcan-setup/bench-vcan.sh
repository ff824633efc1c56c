#!/usr/bin/env bash
# The real-time benchmarks on real vcan: builds harness/benches/realtime_jitter.rs and the C
# baseline (vcan-setup/bench/can_round_trip.c), runs both in one vcan-vm.sh run (a UML guest
# where the host has no CAN) and prints the Rust/C round-trip ratio.
set -euo pipefail
cd "$(dirname "$0")/.."
bench=$(cargo bench -p cmor-harness --bench realtime_jitter --no-run --message-format=json 2>/dev/null |
    python3 -c 'import json,sys; print([m["executable"] for m in map(json.loads, sys.stdin) if m.get("executable") and m.get("target",{}).get("name")=="realtime_jitter"][-1])')
mkdir -p target/vcan-bench
gcc -O2 -Wall -pthread -o target/vcan-bench/can_round_trip vcan-setup/bench/can_round_trip.c
out=target/vcan-bench/output.txt
vcan-setup/vcan-vm.sh sh -c "'$bench' --vcan && target/vcan-bench/can_round_trip" | tee "$out"
rust=$(grep "Rust SocketCanPort" "$out" | sed 's/.*p50 \([0-9.]*\) µs.*/\1/')
c=$(grep "C raw sockets" "$out" | sed 's/.*p50 \([0-9.]*\) µs.*/\1/')
python3 -c "print(f'  round trip Rust / C (p50): {float($rust) / float($c):.2f} (target ≤ 1.5)')"
