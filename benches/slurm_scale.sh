#!/usr/bin/env bash
# An array of N tiny runs through Slurm (default 500: `--preset paper --episodes 5`, each task
# training 5 episodes and evaluating its model on the protocol's 100 courses), and the same
# plan through the local pool, on this machine: checks that every run finished once (none lost,
# none run twice) and prints the time Slurm adds per run.
# Usage: benches/slurm_scale.sh [N] [OUT]   (SLURM_CONF names the cluster; .ci/slurm-up starts one)
set -euo pipefail
n="${1:-500}"
out="$(mkdir -p "${2:-/tmp/flapai-slurm-scale}" && cd "${2:-/tmp/flapai-slurm-scale}" && pwd)"
flapai="${FLAPAI_BIN:-$(dirname "$0")/../target/release/flapai}"
rm -rf "$out/slurm" "$out/local"
cpus="$(sinfo -h -o '%C' | awk -F/ '{print $4}')"
plan=(experiment seeds --preset paper --seeds "$n" --episodes 5)

start=$(date +%s.%N)
"$flapai" "${plan[@]}" --out "$out/local" --jobs "$cpus" >/dev/null 2>"$out/local.log"
local_s=$(echo "$(date +%s.%N) - $start" | bc)

start=$(date +%s.%N)
"$flapai" "${plan[@]}" --out "$out/slurm" --executor slurm --wait >/dev/null 2>"$out/slurm.log"
slurm_s=$(echo "$(date +%s.%N) - $start" | bc)

# Each run: 5 episodes recorded, one task log that says it finished, the local run's figures.
finished=$(cat "$out"/slurm/logs/slurm-*.log | grep -c ": seed [0-9]* finished: " || true)
logs=$(ls "$out"/slurm/logs/slurm-*.log | wc -l)
short=0
for k in $(seq 0 $((n - 1))); do
    rows=$(($(wc -l < "$out/slurm/seed-$k/metrics.csv") - 1))
    [ "$rows" = 5 ] || short=$((short + 1))
done
same=$(jq -c '[.results[].protocol]' "$out/slurm/report.json")
want=$(jq -c '[.results[].protocol]' "$out/local/report.json")
echo "runs: $n; task logs: $logs; tasks that finished a run: $finished; runs without 5 rows: $short"
[ "$same" = "$want" ] && echo "protocol figures: equal to the local pool's, run for run" ||
    echo "protocol figures: DIFFERENT from the local pool's"
echo "local pool ($cpus at a time): ${local_s} s; Slurm array ($cpus CPUs): ${slurm_s} s"
echo "Slurm adds $(echo "scale=3; ($slurm_s - $local_s) * $cpus / $n" | bc) s of a CPU per run"
