#!/usr/bin/env bash
# Runs that outlive their Slurm time limit: two `--preset paper --episodes 25000` runs (about a
# minute and a half each here) submitted with `--time 1 --signal-seconds 30`, so that each gets
# SIGUSR1 about 30 s into every start, checkpoints, requeues itself and resumes; then the same
# plan through the local pool. Prints the stops and checks that the figures and every episode's
# row (less the wall-clock columns) equal the uninterrupted runs'.
# Usage: benches/slurm_time_limit.sh [OUT]   (SLURM_CONF names the cluster)
set -euo pipefail
out="$(mkdir -p "${1:-/tmp/flapai-slurm-time-limit}" && cd "${1:-/tmp/flapai-slurm-time-limit}" && pwd)"
flapai="${FLAPAI_BIN:-$(dirname "$0")/../target/release/flapai}"
rm -rf "$out/local" "$out/slurm"
plan=(experiment seeds --preset paper --seeds 2 --episodes 25000 --jobs 2)
time "$flapai" "${plan[@]}" --out "$out/local" -- --checkpoint-every=500 >/dev/null 2>&1
time "$flapai" "${plan[@]}" --out "$out/slurm" --executor slurm --time 1 --signal-seconds 30 \
    --wait -- --checkpoint-every=500 >/dev/null 2>&1
grep -h "stopped at\|requeued\|finished:" "$out"/slurm/logs/slurm-*.log | sort
want=$(jq -c '[.results[].protocol]' "$out/local/report.json")
got=$(jq -c '[.results[].protocol]' "$out/slurm/report.json")
[ "$got" = "$want" ] && echo "protocol figures equal the uninterrupted runs'" ||
    { echo "protocol figures DIFFER: $got vs $want"; exit 1; }
for k in 0 1; do
    if cmp -s <(cut -d, -f1-10 "$out/local/seed-$k/metrics.csv") \
        <(cut -d, -f1-10 "$out/slurm/seed-$k/metrics.csv"); then
        echo "seed $k: every episode's row equals the uninterrupted run's"
    else
        echo "seed $k: rows DIFFER"; exit 1
    fi
done
