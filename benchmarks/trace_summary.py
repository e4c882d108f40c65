"""Summarize a `jax.profiler` perfetto trace: total time per event name, device (GPU) events first.

    python benchmarks/trace_summary.py TRACE_DIR [--top 40]

Reads the newest `perfetto_trace.json.gz` under TRACE_DIR (written by `--profile` of
benchmarks/hierarchy.py). Events are grouped by name (XLA fusion / kernel names); each row gives
the count, the summed duration and the share of all events of its kind (device or host).
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os


def load(trace_dir):
    files = sorted(glob.glob(os.path.join(trace_dir, "**", "perfetto_trace.json.gz"), recursive=True),
                   key=os.path.getmtime)
    if not files:
        raise SystemExit(f"no perfetto_trace.json.gz under {trace_dir}: run the benchmark with --profile")
    with gzip.open(files[-1], "rt") as fh:
        return json.load(fh)


def summarize(trace, top=40):
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    procs = {e["pid"]: e["args"].get("name", "") for e in events
             if e.get("ph") == "M" and e.get("name") == "process_name"}
    groups = {"device": collections.defaultdict(lambda: [0, 0.0]),
              "host": collections.defaultdict(lambda: [0, 0.0])}
    for e in events:
        if e.get("ph") != "X":
            continue
        kind = "device" if "gpu" in procs.get(e["pid"], "").lower() else "host"
        g = groups[kind][e["name"]]
        g[0] += 1
        g[1] += float(e.get("dur", 0.0))
    lines = []
    for kind, g in groups.items():
        total = sum(v[1] for v in g.values())
        if not g:
            continue
        lines.append(f"## {kind}: {total / 1e3:.2f} ms summed over {sum(v[0] for v in g.values())} events")
        lines.append("| name | count | total ms | share |")
        lines.append("|---|---|---|---|")
        for name, (n, dur) in sorted(g.items(), key=lambda kv: -kv[1][1])[:top]:
            lines.append(f"| `{name[:80]}` | {n} | {dur / 1e3:.3f} | {dur / max(total, 1e-9):.1%} |")
        lines.append("")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("trace_dir")
    ap.add_argument("--top", type=int, default=40)
    a = ap.parse_args()
    print(summarize(load(a.trace_dir), a.top))


if __name__ == "__main__":
    main()
