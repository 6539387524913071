#!/usr/bin/env python3
"""Re-evaluates the stage models of a `regen continual` run at other inference settings.

  continual_reeval.py --regen BIN --run OUT --dest DIR [--exec-horizon K] [--trials N]
                      [--methods a,b] [--stages 2,5] [--extra RUN=NAME ...]

For every method of OUT/plan.json (or --methods) and every stage whose model is still in OUT, runs
`regen eval` on the tasks seen up to that stage (test split, the plan's temperature, flow steps and
step budget, `--exec-horizon K` instead of the plan's) and writes DIR/<method>-s<stage>.json, plus
DIR/base.json for the plan's base model on the base stage's tasks (--stages: only those stages). --extra runs another folder
with the same layout (an ablation run) under the prefix NAME. Results already in DIR are kept, so
an interrupted run goes on. Then it writes DIR/table.md: per stage and task, the run's own rate
(from done.json, at the plan's settings) beside the re-evaluated one.

PackNet is skipped: its stage model answers task k with the weights of stages <= k only, which
`regen eval` on the saved model cannot do.
"""

import argparse
import json
import os
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import continual_records  # noqa: E402


def die(msg):
    sys.exit(f"continual_reeval: error: {msg}")


def load(path):
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError) as e:
        die(f"{path}: {e}")


def write_atomic(path, text):
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def evaluate(a, plan, model, tasks, dest):
    if os.path.exists(dest):
        return load(dest)
    ev = plan["eval"]
    cmd = [a.regen, "--json", "--quiet", "eval", "--model", model, "--suite", plan["suite"],
           "--tasks", ",".join(map(str, tasks)), "--trials", str(a.trials or ev["trials"]),
           "--temperature", str(ev["temperature"]), "--flow-steps", str(ev["flow_steps"]),
           "--exec-horizon", str(a.exec_horizon)]
    if ev.get("step_budget"):
        cmd += ["--max-steps", str(ev["step_budget"])]
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        die(f"{' '.join(cmd)} failed: {out.stderr.strip().splitlines()[-1:]}")
    write_atomic(dest, out.stdout)
    res = json.loads(out.stdout)
    print(f"{os.path.basename(dest)}: {[t['success_rate'] for t in res['tasks']]}", flush=True)
    return res


def stages_of(run, plan, methods, prefix, only):
    """(name, method, stage, model stem, tasks seen, done.json rates) for every kept stage model."""
    seen, rows = [], []
    stage_tasks = plan["plan"]["stages"]
    for s, tasks in enumerate(stage_tasks, start=1):
        seen = seen + tasks
        if s == 1 or (only and s not in only):
            continue
        for m in methods:
            if m == "packnet":
                continue
            folder = os.path.join(run, m, f"stage-{s}")
            if not os.path.exists(os.path.join(folder, "model.safetensors")):
                continue
            done = load(os.path.join(folder, "done.json"))
            rows.append((f"{prefix}{m}-s{s}", m, s, os.path.join(folder, "model"), list(seen), done["rates"]))
    return rows


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[1])
    p.add_argument("--regen", required=True)
    p.add_argument("--run", required=True)
    p.add_argument("--dest", required=True)
    p.add_argument("--exec-horizon", type=int, default=16)
    p.add_argument("--trials", type=int, default=0, help="trials per task (default: the plan's)")
    p.add_argument("--methods", default="")
    p.add_argument("--stages", default="", help="comma-separated stage numbers (default: every stage)")
    p.add_argument("--extra", action="append", default=[], help="ABLATION_RUN=NAME")
    a = p.parse_args()
    plan = continual_records.load_plan(a.run)
    methods = a.methods.split(",") if a.methods else plan["methods"]
    os.makedirs(a.dest, exist_ok=True)
    base_tasks = plan["plan"]["stages"][0]
    base = evaluate(a, plan, plan["base_model"], base_tasks, os.path.join(a.dest, "base.json"))
    base_own = load(os.path.join(a.run, "base-eval.json"))
    try:
        only = {int(x) for x in a.stages.split(",")} if a.stages else set()
    except ValueError:
        die(f"--stages {a.stages}: expected comma-separated stage numbers")
    rows = stages_of(a.run, plan, methods, "", only)
    for spec in a.extra:
        run, _, name = spec.partition("=")
        if not name:
            die(f"--extra {spec}: expected RUN=NAME")
        extra_plan = continual_records.load_plan(run)
        rows += stages_of(run, extra_plan, extra_plan["methods"], name + ":", only)
    lines = [f"# {plan['suite']}: stage models at execution horizon {a.exec_horizon}",
             "",
             f"Success in %, test split, {a.trials or plan['eval']['trials']} trials per task; "
             f"`plan` = the run's own evaluation (execution horizon {plan['eval']['exec_horizon']}, "
             f"{plan['eval']['trials']} trials), `K={a.exec_horizon}` = `regen eval --exec-horizon "
             f"{a.exec_horizon}` on the same model. Written by `native/scripts/continual_reeval.py`.",
             "",
             f"| model | stage | plan: tasks 0.. | K={a.exec_horizon}: tasks 0.. | mean, plan | mean, K={a.exec_horizon} |",
             "|---|---|---|---|---|---|"]

    def fmt(rates):
        return ", ".join(f"{100 * r:.0f}" for r in rates)

    def mean(rates):
        return f"{100 * sum(rates) / len(rates):.1f}"

    own = [t["success_rate"] for t in base_own["tasks"]]
    k = [t["success_rate"] for t in base["tasks"]]
    lines.append(f"| base | 1 | {fmt(own)} | {fmt(k)} | {mean(own)} | {mean(k)} |")
    for name, _m, s, model, tasks, rates in rows:
        res = evaluate(a, plan, model, tasks, os.path.join(a.dest, name.replace(":", "-") + ".json"))
        own = [rates[str(t)] for t in tasks]
        k = [t["success_rate"] for t in res["tasks"]]
        lines.append(f"| {name} | {s} | {fmt(own)} | {fmt(k)} | {mean(own)} | {mean(k)} |")
    write_atomic(os.path.join(a.dest, "table.md"), "\n".join(lines) + "\n")
    print(f"wrote {os.path.join(a.dest, 'table.md')}")


if __name__ == "__main__":
    main()
