"""Shared by the side-by-side benchmarks' summaries (bench_vs_torch.sh, web/tests/bench_vs_ort.sh)."""

import json
import sys


def last_json(path, who):
    """The last JSON object of a run's stdout (regen pretty-prints it over several lines); a file
    without one ends the script with a one-line error prefixed by `who`."""
    lines = path.read_text().splitlines()
    for i in range(len(lines) - 1, -1, -1):
        if lines[i].startswith("{"):
            try:
                return json.loads("\n".join(lines[i:]))
            except json.JSONDecodeError:
                continue
    sys.exit(f"{who}: error: no JSON result in {path}")
