#!/usr/bin/env bash
# Fuzzes one target for a fixed time (not part of CI or scripts/test.sh):
#   ./scripts/fuzz.sh TARGET [SECONDS]     TARGET: tracks2d | tracks2d_stream | coco | alphapose | openpose | mmpose | bvh | model_loading
# Needs cargo-fuzz (`cargo install cargo-fuzz`) and a nightly toolchain. One process (no -jobs);
# the corpus grows in fuzz/corpus/TARGET (seeded from fuzz/seeds/TARGET), crashes land in
# fuzz/artifacts/TARGET. Prints the executions and the time at the end.
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
target=${1:?usage: scripts/fuzz.sh TARGET [SECONDS]}
seconds=${2:-600}
mkdir -p "corpus/$target" "artifacts/$target"
if [ -d "seeds/$target" ]; then cp -n seeds/"$target"/* "corpus/$target/" 2>/dev/null || true; fi
# No sanitizer: the code under test is safe Rust, and without ASan both the build and each
# execution are several times faster. Debug assertions stay on (overflow checks).
cargo +nightly fuzz build -s none --release "$target"
log=$(mktemp)
start=$(date +%s)
set +e
cargo +nightly fuzz run -s none --release "$target" "corpus/$target" -- \
    -max_total_time="$seconds" -rss_limit_mb=4096 -timeout=10 \
    -artifact_prefix="artifacts/$target/" -print_final_stats=1 2>&1 | tee "$log"
rc=${PIPESTATUS[0]}
set -e
end=$(date +%s)
execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
crashes=$(ls "artifacts/$target" | wc -l)
echo "fuzz $target: ${execs:-?} executions in $((end - start)) s, exit code $rc, $crashes file(s) in fuzz/artifacts/$target"
rm -f "$log"
exit "$rc"
