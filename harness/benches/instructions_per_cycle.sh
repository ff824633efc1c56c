#!/usr/bin/env bash
# Instructions per 1 ms lockstep cycle, counted by valgrind's callgrind: a figure that does not
# depend on the machine's clock or load, for comparing changes to the loop's speed (the wall-clock
# bench, lockstep_speed, varies by machine and neighbour). The scenario is the speed bench's:
# the ideal kinematic plant on the paper's circle, no recording, 30 simulated seconds.
#
# Usage: harness/benches/instructions_per_cycle.sh   (needs valgrind: apt-get install valgrind)
set -euo pipefail
cd "$(dirname "$0")/../.."
command -v valgrind >/dev/null || { echo "valgrind is missing: apt-get install valgrind" >&2; exit 2; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cat > "$work/bench.toml" <<'TOML'
name = "bench"
duration_s = 30.0
control_period_s = 0.001
seed = 1
[slip]
right_ratio = 0.1
left_ratio = 0.1
[trajectory]
kind = "circle"
radius_m = 1.5
speed_m_s = 1.0
TOML
cargo build --release -p cmor-harness --bin harness >&2
# Exit 1 is a failed assertion (a 1 ms period does not fit the 1 Mbit/s CAN bus: `bus_fits`
# fails, as the README says), not a failed count.
status=0
valgrind --tool=callgrind --callgrind-out-file="$work/callgrind.out" \
    target/release/harness run --no-record --out "$work/runs" "$work/bench.toml" >/dev/null 2>"$work/valgrind.log" || status=$?
[[ $status -le 1 ]] || { cat "$work/valgrind.log" >&2; exit "$status"; }
total=$(grep -o 'refs: *[0-9,]*' "$work/valgrind.log" | tr -dc 0-9)
cycles=30001
echo "instructions: $total in $cycles cycles → $((total / cycles)) per cycle (start-up and metrics included)"
