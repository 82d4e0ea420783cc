#!/usr/bin/env python3
"""Live replanning in the realtime stack: `slosh retarget` issued while the
container moves, idle and with a CPU hog on the planner's core (CPU 0; the
chain runs on CPU 1), runs alternating so both see the same minutes of this
VM's noise (docs/results.md, "Replanning while moving").

Usage (after `cargo build --workspace --release`):
    python3 bench/scripts/replan_latency.py [--requests 20] [--runs 2] [--json]

Per run of sec43 (realtime, TSMC, CBF closed form, default placement): a
request every 1.6 s once the loop runs, alternating between goals, each
planned from the reference state 1 s ahead (planner.replan_lead_s); the
move goes on as long as requests come. Reports: request -> published
latency and planning time (p50, p99, max over all accepted requests),
refusals with their reasons, stack- and machine-attributed deadline misses
of the run, the final error to the last goal.
"""
import json
import os
import statistics
import subprocess
import sys
import time

SLOSH = "target/release/slosh"
SCN = "deploy/scenarios/sec43.toml"
GOALS = ["9,4", "8,1", "10,2", "9,3"]


def pct(v, q):
    if not v:
        return float("nan")
    s = sorted(v)
    return s[min(len(s) - 1, int(round(q * (len(s) - 1))))]


def one(hog, i, requests):
    run = f"bench-replan-{'hog' if hog else 'idle'}-{i}-{os.getpid()}"
    h = subprocess.Popen(["taskset", "-c", "0", "sh", "-c", "while :; do :; done"]) if hog else None
    try:
        p = subprocess.Popen([SLOSH, "run", SCN, "--run", run, "--no-probe", "--json",
                              "--out", f"runs/{run}"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        answers = []
        time.sleep(2.0)
        for k in range(requests):
            o = subprocess.run([SLOSH, "retarget", "--run", run, "--goal", GOALS[k % len(GOALS)],
                                "--json"], capture_output=True, text=True)
            try:
                answers.append(json.loads(o.stdout))
            except json.JSONDecodeError:
                answers.append({"accepted": False, "reason": o.stderr.strip()})
            time.sleep(1.6)
        out, err = p.communicate(timeout=120)
        r = json.loads(out)
    finally:
        if h:
            h.kill()
    acc = [x for x in r["replans"] if x["accepted"]]
    return {
        "load": "hog" if hog else "idle",
        "requests": len(answers),
        "accepted": len(acc),
        "refused": [x["reason"] for x in r["replans"] if not x["accepted"]],
        "latency_ms": [x["latency_ms"] for x in acc],
        "solve_ms": [x["solve_ms"] for x in acc],
        "misses_stack": r["misses_stack"],
        "misses_machine": r["misses_machine"],
        "final_error_mm": r["final_error"] * 1e3,
        "cycles": r["cycles"],
        "e2e_p99_us": r["latency_us"]["p99"],
    }


def main():
    args = sys.argv[1:]
    requests = int(args[args.index("--requests") + 1]) if "--requests" in args else 20
    runs = int(args[args.index("--runs") + 1]) if "--runs" in args else 2
    res = [one(hog, i, requests) for i in range(runs) for hog in (False, True)]
    if "--json" in args:
        print(json.dumps(res))
        return
    print("| load | requests | accepted | latency p50 / p99 / max (ms) | planning p50 / p99 (ms) "
          "| stack misses | machine misses | e2e p99 (µs) | final error (mm) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for x in res:
        lat, sol = x["latency_ms"], x["solve_ms"]
        print(f"| {x['load']} | {x['requests']} | {x['accepted']} | "
              f"{pct(lat, .5):.0f} / {pct(lat, .99):.0f} / {max(lat, default=float('nan')):.0f} | "
              f"{pct(sol, .5):.0f} / {pct(sol, .99):.0f} | {x['misses_stack']} | "
              f"{x['misses_machine']} | {x['e2e_p99_us']:.0f} | {x['final_error_mm']:.3f} |")
    for x in res:
        for why in x["refused"]:
            print(f"refused ({x['load']}): {why}")
    for load in ("idle", "hog"):
        lat = [v for x in res if x["load"] == load for v in x["latency_ms"]]
        if lat:
            print(f"{load}: {len(lat)} replans, latency median {statistics.median(lat):.0f} ms, "
                  f"p99 {pct(lat, .99):.0f} ms")


if __name__ == "__main__":
    main()
