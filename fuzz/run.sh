#!/usr/bin/env bash
# Fuzzes the device-protocol decoder (target `decode`, src/lib.rs) with AFL++ on stable Rust for
# SECONDS (default 45), on one core; fails if AFL saved a crash or a hang. Installs cargo-afl and
# builds AFL++ from source when they are missing (needs a C compiler and make). The findings stay
# in fuzz/out/ (fuzzer_stats, crashes/, queue/). docs/bridge-protocol.md, "Fuzzing the decoder".
set -euo pipefail
cd "$(dirname "$0")"
seconds="${1:-45}"
afl_version=0.18.2 # the afl crate of Cargo.toml is the same release

if ! command -v cc >/dev/null || ! command -v make >/dev/null; then
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq build-essential
fi
if ! cargo afl --version 2>/dev/null | grep -q "^cargo-afl $afl_version "; then
  cargo install --locked cargo-afl --version "$afl_version"
fi
if cargo afl fuzz -h 2>&1 | grep -q "was not built"; then
  cargo afl config --build
fi

# The main workspace's lock: the fuzzed code builds with the dependency versions that ship
# (cargo adds only the afl crate's own).
cp ../Cargo.lock Cargo.lock
cargo afl build --release --bins
bin="${CARGO_TARGET_DIR:-target}/release"
"$bin/seed-corpus" check corpus/decode

# No frequency scaling, core-dump handler or terminal on a CI machine; no core pinning on a
# machine shared with builds (AFL would refuse to start when it finds no idle core).
export AFL_SKIP_CPUFREQ=1 AFL_I_DONT_CARE_ABOUT_MISSING_CRASHES=1 AFL_NO_UI=1 AFL_NO_AFFINITY=1
rm -rf out afl-fuzz.log
# -V stops AFL after SECONDS; the timeout only guards a run that would not stop. Without a UI
# AFL prints a line per queue entry: those go to afl-fuzz.log, its last lines here.
status=0
timeout $((seconds + 300)) cargo afl fuzz -i corpus/decode -o out -V "$seconds" -- "$bin/decode" \
  > afl-fuzz.log 2>&1 || status=$?
tail -n 6 afl-fuzz.log
if [ "$status" -ne 0 ]; then
  echo "fuzz: afl-fuzz exited with $status (afl-fuzz.log)" >&2
  exit 1
fi

stats=out/default/fuzzer_stats
grep -E '^(run_time|execs_done|execs_per_sec|corpus_count|edges_found|total_edges|bitmap_cvg|saved_crashes|saved_hangs) ' "$stats"
crashes=$(find out/default/crashes out/default/hangs -type f ! -name README.txt | sort)
if [ -n "$crashes" ]; then
  echo "fuzz: AFL found inputs that crash or hang the decoder:" >&2
  for input in $crashes; do
    echo "== $input" >&2
    od -An -tx1 "$input" >&2
    timeout 10 "$bin/decode" < "$input" >&2 || true
  done
  exit 1
fi
echo "fuzz: no crash in ${seconds} s"
