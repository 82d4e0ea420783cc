#!/usr/bin/env python3
"""Live swaps and SIGKILL restarts in the realtime stack, idle and with a CPU
hog on the core that does not carry the chain (docs/results.md, "Swaps and
restarts").

Usage (after `cargo build --workspace --release`):
    python3 bench/scripts/swap_kill.py [--runs 5] [--json]

Per run of sec43 (realtime, CBF closed form, default placement):
  swap: `slosh swap --to lmpc` 3 s after the loop started, `--to smc` 2 s
        later, both from outside while the container moves;
  kill: SIGKILL of the active controller 3 s in (policy restart);
  kill-eso: SIGKILL of the observer 3 s in (restarted by the launcher).
Reports, per case and load: stack-attributed deadline misses, final error,
max |du| at a switch, time from request (or kill) to switch, stale vetoes,
plant safe stops; the runs of a case alternate idle/hog so both see the same
minutes of this VM's noise.
"""
import json
import os
import signal
import statistics
import subprocess
import sys
import time

SLOSH = "target/release/slosh"
SCN = "deploy/scenarios/sec43.toml"


def children(pid):
    out = subprocess.run(["ps", "-o", "pid=,comm=", "--ppid", str(pid)],
                         capture_output=True, text=True).stdout
    return [(int(p), c) for p, c in (l.split(None, 1) for l in out.split("\n") if l.strip())]


def wait_for(pid, comm, timeout=60):
    t0 = time.time()
    while time.time() - t0 < timeout:
        for p, c in children(pid):
            if c.strip() == comm:
                return p
        time.sleep(0.05)
    raise RuntimeError(f"{comm} did not start")


def hog_start():
    # A busy loop pinned to CPU 0 (the chain runs on CPU 1).
    return subprocess.Popen(["taskset", "-c", "0", "sh", "-c", "while :; do :; done"])


def one(case, hog, i):
    run = f"bench-{case}-{'hog' if hog else 'idle'}-{i}-{os.getpid()}"
    h = hog_start() if hog else None
    try:
        p = subprocess.Popen([SLOSH, "run", SCN, "--cbf", "closed-form", "--run", run,
                              "--no-probe", "--json", "--out", f"runs/{run}"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        wait_for(p.pid, "slosh-safety")
        time.sleep(3.0)
        req_ms = []
        if case == "swap":
            for to in ["lmpc", "smc"]:
                t = time.time()
                o = subprocess.run([SLOSH, "swap", "--run", run, "--to", to, "--json"],
                                   capture_output=True, text=True)
                req_ms.append((time.time() - t) * 1e3)
                if o.returncode != 0:
                    print(f"swap to {to}: {o.stderr.strip()}", file=sys.stderr)
                time.sleep(2.0)
        else:
            # ps truncates command names to 15 characters.
            name = "slosh-controll" if case == "kill" else "slosh-eso"
            victim = [c for c, n in children(p.pid) if n.strip().startswith(name)][0]
            os.kill(victim, signal.SIGKILL)
        out, err = p.communicate(timeout=180)
    finally:
        if h:
            h.kill()
            h.wait()
    if not out.strip():
        # A run that ended without its JSON is a result too: show why.
        print(f"{case} {run}: no result (exit {p.returncode}): {err.strip()[-400:]}", file=sys.stderr)
        return None
    r = json.loads(out)
    switched = [s for s in r["swaps"] if s["outcome"] == "switched"]
    killed = [a["cycle"] for a in r["alarms"] if "exited" in a.get("text", "")]
    if case == "kill":
        req_ms = [s["cycle"] - killed[0] for s in switched[:1]] if killed else []
    elif case == "kill-eso":
        back = [a["cycle"] for a in r["alarms"] if "estimates flow again" in a.get("text", "")]
        req_ms = [back[0] - killed[0]] if killed and back else []
    return {
        "misses_stack": r["misses_stack"], "misses_machine": r["misses_machine"],
        "final_error_mm": r["final_error"] * 1e3, "max_eta_mm": r["max_eta"] * 1e3,
        "max_du": max([s["du"] for s in switched], default=0.0),
        "request_to_switch_ms": req_ms, "switches": len(switched),
        "stale": r["vetoes_by_reason"]["stale"], "safe_stop": r["safe_stop_from"],
        "e2e_p99_us": r["latency_us"]["p99"],
    }


def main():
    runs = int(sys.argv[sys.argv.index("--runs") + 1]) if "--runs" in sys.argv else 5
    res = {}
    cases = ["swap", "kill", "kill-eso"]
    if "--cases" in sys.argv:
        cases = sys.argv[sys.argv.index("--cases") + 1].split(",")
    for case in cases:
        for i in range(runs):
            for hog in [False, True]:
                key = f"{case}/{'hog' if hog else 'idle'}"
                res.setdefault(key, []).append(one(case, hog, i))
                print(key, res[key][-1], file=sys.stderr, flush=True)
    if "--json" in sys.argv:
        print(json.dumps(res))
        return
    print("| case | load | runs | stack misses (each) | machine misses (each) | final error mm (max) | max abs(du) m/s² | request→switch ms | stale | safe stops | e2e p99 µs (median) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for key, all_rows in res.items():
        case, load = key.split("/")
        rows = [r for r in all_rows if r is not None]
        if len(rows) < len(all_rows):
            print(f"| {case} | {load} | {len(all_rows)} | {len(all_rows) - len(rows)} run(s) ended without a result | | | | | | | |")
        if not rows:
            continue
        rts = [x for r in rows for x in r["request_to_switch_ms"]]
        print(f"| {case} | {load} | {len(rows)} | {' '.join(str(r['misses_stack']) for r in rows)} "
              f"| {' '.join(str(r['misses_machine']) for r in rows)} "
              f"| {max(r['final_error_mm'] for r in rows):.2f} "
              f"| {max(r['max_du'] for r in rows):.4f} "
              f"| {min(rts, default=0):.0f}-{max(rts, default=0):.0f} "
              f"| {sum(r['stale'] for r in rows)} "
              f"| {sum(r['safe_stop'] is not None for r in rows)} "
              f"| {statistics.median(r['e2e_p99_us'] for r in rows):.0f} |")


if __name__ == "__main__":
    main()
