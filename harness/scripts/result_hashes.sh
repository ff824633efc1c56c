#!/usr/bin/env bash
# The SHA-256 of result.json of every run of every scenario under scenarios/ (every variant),
# with each of the five laws, in lockstep without recording: one line per run, sorted. Two
# builds that print the same lines give the same results to the byte; `diff` names the runs that
# differ. Used to show that a restructuring changed no result.
#
# Usage: harness/scripts/result_hashes.sh [HARNESS] > hashes.txt
#   HARNESS: the harness program to use (default: builds and uses target/release/harness).
# Runs with the repository root as the working directory and relative scenario paths, so that
# two checkouts in different places print comparable lines.
set -euo pipefail
cd "$(dirname "$0")/../.."
harness=${1:-}
if [[ -z $harness ]]; then
    cargo build --release -p cmor-harness --bin harness >&2
    harness=target/release/harness
fi
harness=$(realpath "$harness")
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
laws=(paper paper-fixed-slip shifted pid compensated)
jobs=$(nproc)
# One job per (scenario, law); exit 1 (an assertion failed) is a result like any other, anything
# else is not.
run_one() {
    local harness=$1 work=$2 file=$3 law=$4
    local out="$work/$law/${file%.toml}"
    mkdir -p "$out"
    local status=0
    "$harness" run --no-record --law "$law" --out "$out" "$file" >"$out.stdout" 2>"$out.stderr" || status=$?
    if [[ $status -ne 0 && $status -ne 1 ]]; then
        echo "$file with $law: exit $status" >&2
        cat "$out.stderr" >&2
        return 1
    fi
}
export -f run_one
find scenarios -name '*.toml' | sort | while read -r file; do
    for law in "${laws[@]}"; do printf '%s\0%s\0' "$file" "$law"; done
done | xargs -0 -n 2 -P "$jobs" bash -c 'run_one "$0" "$1" "$2" "$3"' "$harness" "$work"
(cd "$work" && find . -name result.json -print0 | sort -z | xargs -0 sha256sum)
