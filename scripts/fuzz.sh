#!/usr/bin/env bash
# Runs the cargo-fuzz targets one after another, each for SECONDS (default 600), from its
# seeds (the project's own protocols and machine files for the compile and machine targets,
# fuzz/seeds/ for the others; what it finds goes to fuzz/corpus/<target>/, crashes to
# fuzz/artifacts/<target>/), logging to fuzz/logs/<target>.log, and prints one summary
# line per target. Exits 1 if any target crashed, hung or ran out of memory.
#
#   scripts/fuzz.sh [-t SECONDS] [TARGET...]     targets: proto yaml machine reply gcode guard
#
# One libFuzzer process at a time, at `nice` NICE (default 10). Builds with the stable
# toolchain and RUSTC_BOOTSTRAP=1; set TOOLCHAIN=+nightly to use a nightly one instead.
set -euo pipefail
cd "$(dirname "$0")/../fuzz"

secs=600
while getopts "t:h" opt; do
    case $opt in
        t) secs=$OPTARG ;;
        *) sed -n '2,10p' "$0"; exit 2 ;;
    esac
done
shift $((OPTIND - 1))
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    targets=(proto yaml machine reply gcode guard)
fi

toolchain=${TOOLCHAIN:-}
if [ -z "$toolchain" ]; then
    export RUSTC_BOOTSTRAP=1
fi
nice_level=${NICE:-10}

mkdir -p logs
# shellcheck disable=SC2086 # an empty toolchain is no argument
nice -n "$nice_level" cargo $toolchain fuzz build >logs/build.log 2>&1 || {
    cat logs/build.log >&2
    exit 1
}

summary() {
    local t=$1 log=$2 elapsed=$3
    local done execs rate cov ft corp crash took
    done=$(grep -E '^#[0-9]+.*(DONE|cov:)' "$log" | tail -n 1 || true)
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -n 1)
    rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -n 1)
    cov=$(sed -n 's/.* cov: \([0-9]*\).*/\1/p' <<<"$done")
    ft=$(sed -n 's/.* ft: \([0-9]*\).*/\1/p' <<<"$done")
    corp=$(sed -n 's/.* corp: \([^ ]*\).*/\1/p' <<<"$done")
    took=$(sed -n 's/^Done [0-9]* runs in \([0-9]*\) second.*/\1/p' "$log" | tail -n 1)
    took=${took:-$elapsed} # a run that crashed says no `Done`
    crash=$(grep -c -E '^==[0-9]+== ?ERROR: ' "$log" || true)
    if [ -z "$execs" ]; then # a crash ends the run before the final stats
        execs=$(sed -n 's/^#\([0-9]*\).*/\1/p' <<<"$done")
    fi
    printf '%-8s %ss  executions %s  exec/s %s  cov %s  ft %s  corpus %s  crashes %s\n' \
        "$t" "${took:-?}" "${execs:-?}" "${rate:-?}" "${cov:-?}" "${ft:-?}" "${corp:-?}" \
        "$((crash > 0 ? 1 : 0))"
    grep -o -E '(^==[0-9]+== ?ERROR: .*|Test unit written to .*|^SUMMARY: .*)' "$log" | sed 's/^/         /' || true
}

# Seed directories, read but never written: the project's fixtures where they fit, so the
# seeds are the files the tests use, not copies of them. libFuzzer reads a directory with
# its subdirectories, so ../protocols brings protocols/invalid and protocols/hostile too.
seeds_of() {
    case $1 in
        proto | yaml) echo ../protocols ;;
        machine) echo ../examples/machines ../protocols/invalid/machines ;;
        reply) echo seeds/reply ;;
        gcode | guard) echo seeds/gcode ;; # a G-code stream, or a file to send
        *) return 1 ;;
    esac
}

failed=0
for t in "${targets[@]}"; do
    seeds=$(seeds_of "$t") || { echo "no fuzz target $t" >&2; exit 2; }
    mkdir -p "corpus/$t" "artifacts/$t"
    log="logs/$t.log"
    start=$SECONDS
    # shellcheck disable=SC2086 # the toolchain and the seed directories split on spaces
    if ! nice -n "$nice_level" cargo $toolchain fuzz run "$t" "corpus/$t" $seeds -- \
        -max_total_time="$secs" -rss_limit_mb=2048 -timeout=10 -max_len=65536 \
        -print_final_stats=1 </dev/null >"$log" 2>&1; then
        failed=1
    fi
    summary "$t" "$log" "$((SECONDS - start))"
done
exit "$failed"
