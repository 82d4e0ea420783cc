#!/usr/bin/env python3
"""The flight recorder's cost to the loop: realtime runs of sec43 with and
without `--record`, alternating so both see the same minutes of noise
(docs/results.md, "Recording on and off").

Usage (after `cargo build --workspace --release`):
    python3 bench/scripts/record_overhead.py [--pairs 3] [--secs 20] [--hog]

Reports per run: end-to-end p50/p99/p99.9/max, stack and machine misses,
the recorder's kept and lost samples; then the median over runs of each
percentile, off vs on, and their ratio.
"""
import json
import os
import statistics
import subprocess
import sys

SLOSH = "target/release/slosh"
SCN = "deploy/scenarios/sec43.toml"


def one(record, i, secs, hog):
    run = f"recov{os.getpid()}-{i}-{'on' if record else 'off'}"
    out = f"runs/{run}"
    args = [SLOSH, "run", SCN, "--cbf", "closed-form", "--duration", str(secs), "--run", run,
            "--out", out, "--json", "--no-probe"]
    if record:
        args += ["--record", f"{out}.slog"]
    h = subprocess.Popen(["taskset", "-c", "0", "sh", "-c", "while :; do :; done"]) if hog else None
    try:
        p = subprocess.run(args, capture_output=True, text=True)
    finally:
        if h:
            h.kill()
    r = json.loads(p.stdout)
    if record:
        os.remove(f"{out}.slog")
    rec = r.get("recorder") or {}
    return {
        "record": record,
        "p50": r["latency_us"]["p50"], "p99": r["latency_us"]["p99"],
        "p999": r["latency_us"]["p999"], "max": r["latency_us"]["max"],
        "stack": r["misses_stack"], "machine": r["misses_machine"],
        "kept": sum((rec.get("kept") or {}).values()) if rec else None,
        "lost": sum((rec.get("lost") or {}).values()) if rec else None,
    }


def main():
    a = sys.argv[1:]
    pairs = int(a[a.index("--pairs") + 1]) if "--pairs" in a else 3
    secs = float(a[a.index("--secs") + 1]) if "--secs" in a else 20.0
    hog = "--hog" in a
    runs = []
    for i in range(pairs):
        for rec in (False, True):
            runs.append(one(rec, i, secs, hog))
            x = runs[-1]
            print(f"record {'on ' if rec else 'off'}  p50 {x['p50']:7.1f}  p99 {x['p99']:7.1f}  "
                  f"p99.9 {x['p999']:7.1f}  max {x['max']:8.1f}  misses {x['stack']}/{x['machine']}  "
                  f"kept {x['kept']} lost {x['lost']}", flush=True)
    for q in ("p50", "p99", "p999", "max"):
        off = statistics.median(r[q] for r in runs if not r["record"])
        on = statistics.median(r[q] for r in runs if r["record"])
        print(f"median {q:5}: off {off:8.1f}  on {on:8.1f}  on/off {on / off:.2f}")


if __name__ == "__main__":
    main()
