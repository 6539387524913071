#!/usr/bin/env python3
"""Runs whole methods of a `regen continual` run inside a time-limited session (a 3-hour sandbox
session, a cluster job's walltime) and carries what finished to the next one through git.

A method's stages (its *chain*) must all finish in one session: the stage models (8 MB each) stay
in the run folder, which may not outlive the session, while the small records travel in git
(`continual_records.py`). So this script

1. restores the records of earlier sessions from RECORDS into OUT (when RECORDS holds a plan);
2. lets `regen continual` prepare the run (plan.json, demonstrations, the base evaluation) and
   stops it before its workers get far (it runs them in its own order, longest first);
3. runs the chosen methods as `--only` workers, `--jobs` at a time, in the order given, starting
   none after `--last-start` (the session's end minus a chain's length);
4. after each worker ends, saves the finished methods' records into RECORDS and runs `--after`
   (e.g. a `git commit` of RECORDS), so a session cut off later loses only the chains running.

Usage:
  continual_session.py --regen BIN --suite object --out out/object-stages5 \\
      --records docs/results/object-stages5/run --last-start 20:50 --jobs 2 \\
      [--after 'git add R && git commit -m records -- R'] seq-ft er regen-chunk regen
  (methods already finished are skipped; the run's other flags go after `--`)

Worker logs go to OUT/<method>/log.txt, this script's to stdout.
"""

import argparse
import datetime
import glob
import os
import signal
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import continual_records  # noqa: E402


def log(msg):
    print(f"{datetime.datetime.now():%H:%M:%S} {msg}", flush=True)


def parse_clock(text):
    """Today's HH:MM (local time) as a timestamp."""
    try:
        t = datetime.datetime.strptime(text, "%H:%M").time()
    except ValueError:
        raise SystemExit(f"error: --last-start {text!r} is not HH:MM")
    return datetime.datetime.combine(datetime.date.today(), t).timestamp()


def base_command(a):
    # At least 2 jobs: with one, the parent runs the methods in its own process and never starts
    # the worker whose log tells `prepare` that the plan, demos and base evaluation are written.
    # A worker (`--only`, one method) runs in its own process whatever the number.
    return [a.regen, "continual", "--suite", a.suite, "--preset", a.preset, "--methods", "all",
            "--out", a.out, "--jobs", str(max(2, a.jobs))] + a.extra


def worker_logs(out):
    """Size and time of every worker log: a worker that starts creates or appends to its log."""
    logs = {}
    for f in glob.glob(os.path.join(out, "*", "log.txt")):
        st = os.stat(f)
        logs[f] = (st.st_size, st.st_mtime_ns)
    return logs


def check_methods(a, plan):
    unknown = [m for m in a.methods if m not in plan["methods"]]
    if unknown:
        raise SystemExit(f"error: {', '.join(unknown)} not in the run's methods ({', '.join(plan['methods'])})")


def prepare(a):
    """Runs the parent until it starts a worker (plan, demos and base evaluation are then written)."""
    before = worker_logs(a.out)
    parent = subprocess.Popen(base_command(a), stdin=subprocess.DEVNULL, start_new_session=True)
    while parent.poll() is None:
        if worker_logs(a.out) != before:
            os.killpg(parent.pid, signal.SIGTERM)
            parent.wait()
            log("prepared (plan, demos, base evaluation); the parent's own workers stopped")
            return True
        time.sleep(2)
    # The parent ended by itself: either every method is done (it assembled the table) or it failed.
    if parent.returncode != 0:
        raise SystemExit(f"error: `{' '.join(base_command(a))}` exited with {parent.returncode}")
    log("the parent finished the run by itself (every method was done)")
    return False


def finished(a, m):
    plan = continual_records.load_plan(a.out)
    return m in continual_records.finished_methods(a.out, plan)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--regen", required=True, help="the regen binary")
    p.add_argument("--suite", required=True)
    p.add_argument("--preset", default="paper")
    p.add_argument("--out", required=True, help="the run folder")
    p.add_argument("--records", required=True, help="the folder (in git) that carries the records")
    p.add_argument("--last-start", required=True, help="HH:MM: start no method after this")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--after", help="shell command run after each save (e.g. a git commit of --records)")
    p.add_argument("methods", nargs="+", help="methods in the order to run them; `--` then extra run flags")
    argv = sys.argv[1:]
    extra = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    a = p.parse_args(argv)
    a.extra = extra
    last_start = parse_clock(a.last_start)
    if a.jobs < 1:
        raise SystemExit("error: --jobs must be at least 1")

    if os.path.exists(os.path.join(a.records, "plan.json")):
        check_methods(a, continual_records.load_plan(a.records))
        continual_records.carry(a.records, a.out, "restore")
    if not prepare(a):
        return 0
    plan = continual_records.load_plan(a.out)
    check_methods(a, plan)
    queue = [m for m in a.methods if not finished(a, m)]
    log(f"to run: {', '.join(queue) or 'nothing'}")
    env = dict(os.environ, RAYON_NUM_THREADS="1")
    running = {}
    while queue or running:
        while queue and len(running) < a.jobs and time.time() < last_start:
            m = queue.pop(0)
            os.makedirs(os.path.join(a.out, m), exist_ok=True)
            with open(os.path.join(a.out, m, "log.txt"), "a") as err:
                running[m] = subprocess.Popen(base_command(a) + ["--only", m, "--quiet"], env=env,
                                              stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err)
            log(f"started {m} (pid {running[m].pid})")
        if not running:
            log(f"not started (after {a.last_start}): {', '.join(queue)}")
            break
        time.sleep(10)
        for m in [m for m, w in running.items() if w.poll() is not None]:
            rc = running.pop(m).returncode
            log(f"{m} exited with {rc}{'' if finished(a, m) else ' before its last stage'}")
            continual_records.carry(a.out, a.records, "save")
            if a.after:
                subprocess.run(a.after, shell=True, check=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
