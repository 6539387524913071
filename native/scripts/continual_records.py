#!/usr/bin/env python3
"""Carries a `regen continual` run across checkouts without its model weights.

A run folder (`--out`) holds stage models of 8 MB each, which do not belong in git, and small
records: `plan.json`, `commit.txt`, `base-eval.json` and one `done.json` per finished stage. A
method whose every stage is done needs nothing but its records: rerunning the command says "done
before" for each stage and assembles the table from them. So:

  continual_records.py save OUT DEST      copies the records of OUT's finished methods into DEST
  continual_records.py restore DEST OUT   copies them back into a (new or matching) run folder

`save` skips methods with an unfinished stage (they need their models to go on; they start again
from stage 1 in a new checkout). `restore` refuses an OUT whose plan.json differs from DEST's, and
never overwrites a record that is already there. The demonstrations are not carried: the command
records them again, seeded, when OUT/demos is missing.
"""

import filecmp
import json
import os
import shutil
import sys

TOP = ["plan.json", "commit.txt", "base-eval.json"]


def finished_methods(out, plan):
    """Methods of the plan whose every stage has its done.json."""
    stages = len(plan["plan"]["stages"])
    done = []
    for m in plan["methods"]:
        if all(os.path.exists(os.path.join(out, m, f"stage-{s}", "done.json")) for s in range(1, stages + 1)):
            done.append(m)
    return done


def copy_new(src, dst):
    """Copies src to dst atomically unless dst exists; returns whether it copied."""
    if os.path.exists(dst):
        if not filecmp.cmp(src, dst, shallow=False):
            raise SystemExit(f"error: {dst} exists and differs from {src}")
        return False
    os.makedirs(os.path.dirname(dst), exist_ok=True)
    tmp = dst + ".tmp"
    shutil.copyfile(src, tmp)
    os.replace(tmp, dst)
    return True


def load_plan(folder):
    path = os.path.join(folder, "plan.json")
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError) as e:
        raise SystemExit(f"error: {path}: {e}")


def carry(src, dst, what):
    plan = load_plan(src)
    if os.path.exists(os.path.join(dst, "plan.json")) and load_plan(dst) != plan:
        raise SystemExit(f"error: {dst}/plan.json is another run's plan than {src}/plan.json")
    methods = finished_methods(src, plan)
    copied = 0
    for name in TOP:
        if os.path.exists(os.path.join(src, name)):
            copied += copy_new(os.path.join(src, name), os.path.join(dst, name))
    for m in methods:
        for s in range(1, len(plan["plan"]["stages"]) + 1):
            rel = os.path.join(m, f"stage-{s}", "done.json")
            copied += copy_new(os.path.join(src, rel), os.path.join(dst, rel))
    left = [m for m in plan["methods"] if m not in methods]
    print(f"{what}: {len(methods)} finished method(s) ({', '.join(methods) or 'none'}), {copied} file(s) copied; "
          f"not finished: {', '.join(left) or 'none'}")


def main(argv):
    if len(argv) != 4 or argv[1] not in ("save", "restore"):
        print("usage: continual_records.py save OUT DEST | restore DEST OUT", file=sys.stderr)
        return 64
    src, dst = argv[2], argv[3]
    if not os.path.isdir(src):
        print(f"error: {src} is not a folder", file=sys.stderr)
        return 66
    carry(src, dst, argv[1])
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
