#!/bin/bash
# One benchmark window of the CNN's CPU kernels against PyTorch (docs/speed.md): for each round,
# `flapai bench --nets` at each SIMD level given, then PyTorch's reference on 1 frame and on 2
# stacked frames (a copy of ../shared/reference/cnn_step.py with a 2-channel input), all held to
# the same CPU in turn. Prints one table of ratios at the end.
#
#   benches/cnn_window.sh [ROUNDS] [LEVELS]     e.g. benches/cnn_window.sh 3 "avx2 scalar"
#
# Needs: a release build (FLAPAI_BIN, default $CARGO_TARGET_DIR/release/flapai), the reference
# venv of ../shared/reference/setup.sh (REF_PY, default /tmp/flapai-ref-venv/bin/python). Pause
# background work first (kill -STOP). PyTorch is held to AVX2 (ATEN_CPU_CAPABILITY=avx2
# ONEDNN_MAX_CPU_ISA=AVX2) unless TORCH_ISA=native.
set -euo pipefail
rounds=${1:-3}
levels=${2:-"avx2 scalar"}
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${FLAPAI_BIN:-${CARGO_TARGET_DIR:-$here/target}/release/flapai}
py=${REF_PY:-/tmp/flapai-ref-venv/bin/python}
ref=${REF_DIR:-$here/../shared/reference}
out=${OUT:-$(mktemp -d /tmp/cnn-window.XXXX)}
mkdir -p "$out"
[ -x "$bin" ] || { echo "no flapai binary at $bin (cargo build --release, or FLAPAI_BIN=...)" >&2; exit 1; }
echo "flapai: $bin, built $(date -r "$bin" "+%F %T")" >&2
[ -x "$py" ] || { echo "no reference python at $py (../shared/reference/setup.sh, or REF_PY=...)" >&2; exit 1; }
[ -f "$ref/cnn_step.py" ] || { echo "no $ref/cnn_step.py (REF_DIR=...)" >&2; exit 1; }
# The 2-frame reference: the same script, a 2-channel input.
mkdir -p "$out/ref2"
cp "$ref"/{cnn_step.py,_torchbench.py,_common.py} "$out/ref2/"
sed -i 's/^INPUT = (1, 80, 80)/INPUT = (2, 80, 80)/; s/nn.Conv2d(1, 16, 5, stride=2)/nn.Conv2d(2, 16, 5, stride=2)/' \
  "$out/ref2/cnn_step.py"
grep -q '^INPUT = (2, 80, 80)' "$out/ref2/cnn_step.py" || { echo "cnn_step.py changed: no 2-frame copy" >&2; exit 1; }
torch_env=(ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2)
[ "${TORCH_ISA:-avx2}" = native ] && torch_env=()
for r in $(seq "$rounds"); do
  for l in $levels; do
    FLAPAI_SIMD=$l "$bin" bench --nets --seconds 2 > "$out/flapai-$l-$r.jsonl"
  done
  env "${torch_env[@]}" "$py" "$ref/cnn_step.py" --threads 2 --seconds 3 > "$out/torch1-$r.json" 2> "$out/torch1-$r.err"
  env "${torch_env[@]}" "$py" "$out/ref2/cnn_step.py" --threads 2 --seconds 3 > "$out/torch2-$r.json" 2> "$out/torch2-$r.err"
  cat /proc/loadavg >> "$out/loadavg.txt"
done
python3 - "$out" "$rounds" $levels <<'PY'
import json, sys
out, rounds, levels = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
cases = [("train_b32", "train step b32, per s"), ("act_b32_rows", "b32 inference, rows/s"),
         ("act_b1", "b1 acting, per s")]
print(f"window in {out}; flex backend, 2 threads; ratios flapai / PyTorch, round by round")
for frames, net in ((1, "cnn"), (2, "cnn2")):
    for level in levels:
        for case, label in cases:
            ratios = []
            for r in range(1, rounds + 1):
                ours = {}
                for line in open(f"{out}/flapai-{level}-{r}.jsonl"):
                    d = json.loads(line)
                    if d["backend"] == "flex":
                        ours[d["case"]] = d["per_s"]
                t = json.load(open(f"{out}/torch{frames}-{r}.json"))
                theirs = {"train_b32": t["train"]["b32"]["per_s"],
                          "act_b32_rows": t["infer_no_grad"]["b32"]["per_s"] * 32,
                          "act_b1": t["act_select_b1"]["per_s"]}[case]
                ratios.append(f"{ours[net + '_' + case]:.0f}/{theirs:.0f} = {ours[net + '_' + case] / theirs:.2f}x")
            print(f"{frames} frame(s), {level:6} {label:24} " + " | ".join(ratios))
print("load average per round:", " / ".join(l.split()[0] for l in open(f"{out}/loadavg.txt")))
PY
