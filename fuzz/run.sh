#!/usr/bin/env bash
# Coverage-guided fuzzing of every decoder and loader that takes outside input, with libFuzzer
# (libfuzzer-sys) on the stable toolchain: the targets are built with SanitizerCoverage
# instrumentation (the flags cargo-fuzz passes, without its sanitizer, which needs nightly).
#
#   fuzz/run.sh smoke            # every target for a bounded time (what CI runs)
#   fuzz/run.sh runs N [TARGET]  # N inputs per target (or one target): the long runs
#
# Seeds: the shipped scenarios, configurations and a recording the harness makes; crashes are
# written to fuzz/artifacts/TARGET/ and fail the script. Figures go to stdout, per target.
set -euo pipefail
cd "$(dirname "$0")"

targets=(frame_decode frame_text candump_line nodes_on_the_bus scenario_text controller_config mcap_reader ethercat_frames)
mode=${1:-smoke}
case "$mode" in
    smoke) limit=(-max_total_time=20) ;;
    runs) limit=("-runs=${2:?runs N}"); [ $# -ge 3 ] && targets=("$3") ;;
    *) sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//' >&2; exit 2 ;;
esac

triple=$(rustc -vV | sed -n 's/^host: //p')
export RUSTFLAGS="-Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4 \
-Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table \
-Cllvm-args=-sanitizer-coverage-trace-compares --cfg fuzzing"
# --target keeps the instrumentation out of build scripts and proc macros.
cargo build --release --locked --target "$triple" --bins
bin=target/$triple/release

corpus=target/corpus
for t in "${targets[@]}"; do rm -rf "${corpus:?}/$t" && mkdir -p "$corpus/$t" "artifacts/$t"; done
# Seeds only for the targets this run fuzzes (another run may be using the others' corpora).
running() { [[ " ${targets[*]} " == *" $1 "* ]]; }
seed() { running "$1" && cp "${@:2}" "$corpus/$1/" 2>/dev/null || true; }
seed scenario_text ../scenarios/*.toml ../scenarios/faults/*.toml ../scenarios/paper/*.toml
if running controller_config; then
    printf 'control_period_s = 0.01\n[trajectory]\nkind = "circle"\nradius_m = 1.5\nspeed_m_s = 1.0\n' >"$corpus/controller_config/circle.toml"
fi
if running frame_text; then
    printf '000#8000' >"$corpus/frame_text/nmt"
    printf '181#0F0010270000' >"$corpus/frame_text/tpdo"
fi
running candump_line && printf '(1.000000) can0 181#0F00102700\n' >"$corpus/candump_line/line"
if running mcap_reader; then
    # A real recording of a short run, made by the harness, as the reader's seed.
    seed_run=target/seed-run
    rm -rf "$seed_run"
    mkdir -p "$seed_run"
    sed -e 's/^duration_s = .*/duration_s = 0.3/' ../scenarios/paper-circle.toml | sed -e '/^\[sweep\]/,$d' >"$seed_run/seed.toml"
    harness=../target/debug/harness # built by the test run; else built here, uninstrumented
    [ -x "$harness" ] || (cd .. && env -u RUSTFLAGS cargo build --locked -q -p cmor-harness --bin harness)
    "$harness" run "$seed_run/seed.toml" --out "$seed_run/runs" >/dev/null || true
    find "$seed_run/runs" -name recording.mcap -exec cp {} "$corpus/mcap_reader/" \; 2>/dev/null || true
fi

if running ethercat_frames; then
    # SOEM's captured bring-up, its requests as the target reads frames (u16 length, bytes).
    python3 - ../tests/captures/soem-bring-up.pcapng "$corpus/ethercat_frames/soem-bring-up" <<'PY'
import struct, sys
data, out, at = open(sys.argv[1], "rb").read(), bytearray(), 0
while at + 12 <= len(data):
    kind, length = struct.unpack_from("<II", data, at)
    if kind == 6:
        captured = struct.unpack_from("<I", data, at + 20)[0]
        frame = data[at + 28:at + 28 + captured]
        if frame[6] & 0x02 == 0 and len(out) + 2 + len(frame) <= 65536:
            out += struct.pack("<H", len(frame)) + frame
    at += length
open(sys.argv[2], "wb").write(out)
PY
fi

status=0
for t in "${targets[@]}"; do
    start=$(date +%s%N)
    # A rogue node's input is a sequence of frames and cycles: longer inputs are longer runs.
    max_len=65536
    [ "$t" = nodes_on_the_bus ] && max_len=512
    if "$bin/$t" "$corpus/$t" -artifact_prefix="artifacts/$t/" -max_len=$max_len -rss_limit_mb=2048 \
        -print_final_stats=1 "${limit[@]}" >"target/$t.log" 2>&1; then
        result=ok
    else
        result=FAILED
        status=1
    fi
    runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "target/$t.log" | tail -1)
    seconds=$(awk -v s="$start" -v e="$(date +%s%N)" 'BEGIN { printf "%.1f", (e - s) / 1e9 }')
    coverage=$(grep -o 'cov: [0-9]*' "target/$t.log" | tail -1 | cut -d' ' -f2)
    printf 'fuzz %-18s %-6s %12s inputs in %7s s, coverage %s edges\n' "$t" "$result" "${runs:-?}" "$seconds" "${coverage:-?}"
    if [ "$result" = FAILED ]; then
        tail -40 "target/$t.log"
    fi
done
exit $status
