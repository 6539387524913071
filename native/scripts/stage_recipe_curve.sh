#!/usr/bin/env bash
# The stage recipe's calibration curve (docs/continual.md, "The stage recipe"): Seq-FT of stage 2,
# outside the stage runner but with its recipe (10% warm-up, cosine, no EMA, 2 augmented copies,
# batch 32), then the new task's closed-loop success every SNAP steps and at the end.
#
#   native/scripts/stage_recipe_curve.sh SUITE LR ITERS OUT [SNAP] [TEMPERATURES]
#
# SUITE: object | goal | spatial; the new task is 6, the base model models/<suite>_base.
# TEMPERATURES: space-separated evaluation temperatures (default "0": the models' own).
# Writes OUT/model (the run), OUT/eval_<step>_T<t>.json (50 test trials of task 6) and
# OUT/eval_base_T<t>.json (the base tasks 0-5 after the stage, 10 trials each). Resumable: finished
# files are kept. Uses ./target/release/regen (cargo build --release -p regen-native).
set -euo pipefail
suite=$1 lr=$2 iters=$3 out=$4 snap=${5:-400} temps=${6:-0}
cd "$(dirname "$0")/../.."
R=${REGEN:-./target/release/regen}
demos=$out/demos
mkdir -p "$out"
[ -d "$demos/$suite/task6" ] ||
  $R --quiet sim demos --suite "$suite" --tasks 6 --episodes 50 --split train --res 64 --seed 0 --out "$demos"
if [ ! -e "$out/model/model.json" ] || ! grep -q '"finished": true' "$out/model/progress.json" 2>/dev/null; then
  resume=(); [ -e "$out/model/run.json" ] && resume=(--resume)
  $R --json --quiet train --suite "$suite" --tasks 6 --data "$demos" --init "models/${suite}_base" \
    --iters "$iters" --batch 32 --lr "$lr" --warmup $((iters / 10)) --no-ema --aug-copies 2 \
    --snapshot-every "$snap" --seed 0 --out "$out/model" "${resume[@]}" > "$out/train.json"
fi
for t in $temps; do
  for s in "$out"/model/snapshots/step-*; do
    f="$out/eval_$(basename "$s")_T$t.json"
    [ -s "$f" ] || $R --json --quiet eval --model "$s/model" --suite "$suite" --tasks 6 --trials 50 \
      --temperature "$t" > "$f"
  done
  [ -s "$out/eval_end_T$t.json" ] || $R --json --quiet eval --model "$out/model/model" --suite "$suite" \
    --tasks 6 --trials 50 --temperature "$t" > "$out/eval_end_T$t.json"
  [ -s "$out/eval_base_T$t.json" ] || $R --json --quiet eval --model "$out/model/model" --suite "$suite" \
    --tasks 0-5 --trials 10 --temperature "$t" > "$out/eval_base_T$t.json"
done
python3 - "$out" <<'PY'
import glob, json, os, sys
out = sys.argv[1]
for f in sorted(glob.glob(os.path.join(out, "eval_*.json"))):
    d = json.load(open(f))
    rates = " ".join(f"{t['task']}:{100 * t['success_rate']:.0f}%" for t in d["tasks"])
    print(f"{os.path.basename(f):32s} T {d['predict']['temperature']:<5} {rates}")
PY
