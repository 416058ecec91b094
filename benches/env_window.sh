#!/bin/bash
# One benchmark window of the simulator and the Python envs (docs/speed.md): for each round,
# flapai's `python/benches/env_speed.py`, flappy-bird-gymnasium's `../shared/reference/env_speed.py`
# and `flapai bench` at each SIMD level given, in turn. Prints every round and the medians.
#
#   benches/env_window.sh [ROUNDS] [LEVELS]     e.g. benches/env_window.sh 5 "avx2 scalar"
#
# Needs: a release build (FLAPAI_BIN, default $CARGO_TARGET_DIR/release/flapai), a venv with the
# flapai package (`pip install ./python`; FLAPAI_PY, default $HOME/.cache/flapai-pyvenv/bin/python)
# and one with flappy-bird-gymnasium 0.4.0 (REF_PY, default /tmp/flapai-ref-venv/bin/python; the
# reference's setup.sh makes it). Pause background work first (kill -STOP).
set -euo pipefail
rounds=${1:-5}
levels=${2:-"avx2 scalar"}
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${FLAPAI_BIN:-${CARGO_TARGET_DIR:-$here/target}/release/flapai}
py=${FLAPAI_PY:-$HOME/.cache/flapai-pyvenv/bin/python}
ref_py=${REF_PY:-/tmp/flapai-ref-venv/bin/python}
ref=${REF_DIR:-$here/../shared/reference}
out=${OUT:-$(mktemp -d /tmp/env-window.XXXX)}
mkdir -p "$out"
[ -x "$bin" ] || { echo "no flapai binary at $bin (cargo build --release, or FLAPAI_BIN=...)" >&2; exit 1; }
echo "flapai: $bin, built $(date -r "$bin" "+%F %T")" >&2
[ -x "$py" ] || { echo "no python with flapai at $py (FLAPAI_PY=...)" >&2; exit 1; }
[ -x "$ref_py" ] || { echo "no reference python at $ref_py (REF_PY=...)" >&2; exit 1; }
for r in $(seq "$rounds"); do
  "$py" "$here/python/benches/env_speed.py" --seconds 2 > "$out/py-$r.json"
  "$ref_py" "$ref/env_speed.py" --seconds 2 > "$out/ref-$r.json" 2> "$out/ref-$r.err"
  for l in $levels; do
    FLAPAI_SIMD=$l "$bin" bench --seconds 2 > "$out/bench-$l-$r.json"
  done
  cat /proc/loadavg >> "$out/loadavg.txt"
done
python3 - "$out" "$rounds" $levels <<'PY'
import json, statistics, sys
out, rounds, levels = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
runs = range(1, rounds + 1)
load = lambda name: [json.load(open(f"{out}/{name}-{r}.json")) for r in runs]
py, ref = load("py"), load("ref")
rows = [("flapai env, gymnasium.make, steps/s", [p["env_make_steps_per_s"] for p in py]),
        ("flapai env itself, steps/s", [p["env_raw_steps_per_s"] for p in py]),
        ("flappy-bird-gymnasium headless_make, steps/s",
         [r["headless_make"]["steps_per_s"] for r in ref]),
        ("flapai vector env, 4096 envs, features, env steps/s", [p["vec_features_steps_per_s"] for p in py]),
        ("flapai vector env, 64 envs, frames/s", [p["vec_frames_per_s"] for p in py]),
        ("one call across the boundary, ns", [p["call_noop_ns"] for p in py])]
for l in levels:
    b = load(f"bench-{l}")
    for key, label in [("feature_steps_per_s", "one env, one thread"),
                       ("batch_feature_steps_per_s", "4096 envs, one thread"),
                       ("vec_feature_steps_per_s", "4096 envs, all threads"),
                       ("vec_frame_steps_per_s", "64 frame envs, all threads")]:
        rows.append((f"flapai bench {l}: {label}, steps/s", [x[key] for x in b]))
print(f"window in {out}, {rounds} rounds; median, then every round")
for label, xs in rows:
    print(f"{label}: {statistics.median(xs):,.0f} ({', '.join(f'{x:,.0f}' for x in xs)})")
ratio = [p["env_make_steps_per_s"] / r["headless_make"]["steps_per_s"] for p, r in zip(py, ref)]
print(f"gymnasium.make over headless_make, round by round: {', '.join(f'{x:.1f}x' for x in ratio)}")
PY
