#!/usr/bin/env bash
# Side-by-side CPU benchmark of ReGen's candle WAM and its PyTorch twin (native/scripts/torch_twin.py).
#
#   native/scripts/bench_vs_torch.sh [--json] [--reps N] [--iters N] [--warmup N] [--no-compile]
#
# 1. Sets up a Python venv with torch (${REGEN_TORCH_VENV:-target/torch-venv}; created and filled with
#    `pip install torch numpy safetensors` when it lacks them).
# 2. Builds the release binary, dumps a parity batch of models/object_base
#    (`regen bench parity --out target/parity`) and checks the twin against it; a failed check stops
#    the script.
# 3. For 1 and 2 threads (RAYON_NUM_THREADS for regen, --threads for the twin), N interleaved reps of
#    `regen bench train|infer` (batch 32, 5 flow steps) and of the twin's `bench` with the same work,
#    eager and under torch.compile. The twin uses the parity checkpoint's config (the `small` preset,
#    like `regen bench`); the parameter counts are checked to agree.
#
# Prints a table of median samples/s; with --json the last line of stdout is one JSON object:
#   {"train":{"regen":S,"torch":S,"ratio":R,"torch_compile":S},"infer":{...},"threads":2,
#    "threads_1":{"train":{...},"infer":{...}},"parity":{...}}
# (top-level numbers at 2 threads; ratio = regen / torch eager, of the medians; ratio_paired = the
# median of the per-rep ratios; torch_compile is null when torch.compile failed or --no-compile
# skipped it, with the reason in "torch_compile_error").
set -euo pipefail

die() { echo "bench_vs_torch: error: $*" >&2; exit 1; }

JSON=0 REPS=3 ITERS=10 WARMUP=3 COMPILE=1
BATCH=32 STEPS=5 THREADS=(1 2)
while [ $# -gt 0 ]; do
    case "$1" in
        --json) JSON=1 ;;
        --reps) REPS=${2:?--reps needs a value}; shift ;;
        --iters) ITERS=${2:?--iters needs a value}; shift ;;
        --warmup) WARMUP=${2:?--warmup needs a value}; shift ;;
        --no-compile) COMPILE=0 ;;
        -h|--help) sed -n '2,20p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) die "unknown argument $1 (expected --json, --reps N, --iters N, --warmup N, --no-compile)" ;;
    esac
    shift
done
for v in "$REPS" "$ITERS"; do [[ "$v" =~ ^[1-9][0-9]*$ ]] || die "expected a positive integer, got $v"; done
[[ "$WARMUP" =~ ^[0-9]+$ ]] || die "expected a non-negative integer, got $WARMUP"

cd "$(dirname "$0")/../.."
TWIN=native/scripts/torch_twin.py
REGEN=target/release/regen
DUMP=target/parity
for f in "$TWIN" models/object_base.json models/object_base.safetensors; do
    [ -f "$f" ] || die "missing file $f"
done

# --- 1. torch venv ---
. native/scripts/torch_venv.sh
torch_venv bench_vs_torch 'import torch, numpy, safetensors' torch numpy safetensors

# --- 2. build, parity ---
cargo build --release -p regen-native >&2 || die "cargo build --release -p regen-native failed"
[ -x "$REGEN" ] || die "missing file $REGEN after the build"
"$REGEN" bench parity --model models/object_base --out "$DUMP" >&2 || die "regen bench parity failed"
PARITY_LOG=$(mktemp)
WORK=$(mktemp -d)
trap 'rm -rf "$PARITY_LOG" "$WORK"' EXIT
"$PY" "$TWIN" parity --dump "$DUMP" --steps "$STEPS" >"$PARITY_LOG" \
    || { cat "$PARITY_LOG" >&2; die "the PyTorch twin does not match candle (see above)"; }
cat "$PARITY_LOG" >&2
tail -n 1 "$PARITY_LOG" >"$WORK/parity.json"

# --- 3. speed, reps interleaved ---
# Each run's stdout goes to $WORK/<what>.<threads>.<impl>.<rep>.out.
for rep in $(seq 1 "$REPS"); do
    for t in "${THREADS[@]}"; do
        for what in train infer; do
            echo "bench_vs_torch: rep $rep/$REPS, $t thread(s), $what" >&2
            base="$WORK/$what.$t"
            RAYON_NUM_THREADS=$t "$REGEN" --json bench "$what" --batch "$BATCH" --iters "$ITERS" \
                --warmup "$WARMUP" --flow-steps "$STEPS" >"$base.regen.$rep.out" || die "regen bench $what failed"
            twin=("$PY" "$TWIN" bench --config "$DUMP/model.json" --what "$what" --batch "$BATCH"
                --iters "$ITERS" --warmup "$WARMUP" --threads "$t" --steps "$STEPS")
            OMP_NUM_THREADS=$t "${twin[@]}" >"$base.torch.$rep.out" || die "torch_twin bench $what failed"
            if [ "$COMPILE" = 1 ]; then
                OMP_NUM_THREADS=$t "${twin[@]}" --compile >"$base.compile.$rep.out" \
                    || die "torch_twin bench $what --compile failed"
            fi
        done
    done
done

# --- medians, table, JSON ---
"$PY" - "$WORK" "$JSON" "${THREADS[@]}" <<'EOF'
import json, statistics, sys
from pathlib import Path

sys.path.insert(0, "native/scripts")
import bench_json  # noqa: E402

work, as_json, threads = Path(sys.argv[1]), sys.argv[2] == "1", [int(t) for t in sys.argv[3:]]

def last_json(path):
    return bench_json.last_json(path, "bench_vs_torch")

def cell(what, t):
    runs = {impl: [last_json(p) for p in sorted(work.glob(f"{what}.{t}.{impl}.*.out"))]
            for impl in ("regen", "torch", "compile")}
    params = {r.get("parameters") for r in runs["regen"] + runs["torch"]} - {None}
    if len(params) > 1:
        sys.exit(f"bench_vs_torch: error: regen and the twin benchmark different models ({sorted(params)} parameters)")
    med = lambda rs: statistics.median(r["samples_per_s"] for r in rs)
    regen, torch = med(runs["regen"]), med(runs["torch"])
    errors = [r["error"] for r in runs["compile"] if "error" in r]
    if not runs["compile"]:
        errors = ["skipped (--no-compile)"]
    # Ratio of each rep's regen and torch runs, which ran seconds apart: steadier than the ratio of
    # medians on a host whose speed drifts.
    paired = statistics.median(a["samples_per_s"] / b["samples_per_s"] for a, b in zip(runs["regen"], runs["torch"]))
    out = {"regen": regen, "torch": torch, "ratio": regen / torch, "ratio_paired": paired,
           "torch_compile": None if errors else med(runs["compile"])}
    if errors:
        out["torch_compile_error"] = errors[0]
    return out

table = {t: {what: cell(what, t) for what in ("train", "infer")} for t in threads}
print(f"{'threads':>7}  {'what':<5}  {'regen':>9}  {'torch eager':>11}  {'torch.compile':>13}  {'regen/eager':>11}   (samples/s, medians)")
for t in threads:
    for what, c in table[t].items():
        skipped = c.get("torch_compile_error", "").startswith("skipped")
        tc = f"{c['torch_compile']:.1f}" if c["torch_compile"] is not None else "skipped" if skipped else "failed"
        print(f"{t:>7}  {what:<5}  {c['regen']:>9.1f}  {c['torch']:>11.1f}  {tc:>13}  {c['ratio']:>11.2f}")
        if "torch_compile_error" in c and not skipped:
            print(f"         torch.compile failed: {c['torch_compile_error']}")
if as_json:
    top = max(threads)
    summary = dict(table[top])
    summary["threads"] = top
    for t in threads:
        if t != top:
            summary[f"threads_{t}"] = table[t]
    summary["parity"] = json.loads((work / "parity.json").read_text())
    print(json.dumps(summary))
EOF
