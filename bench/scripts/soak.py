#!/usr/bin/env python3
"""Soak: the realtime stack for a long time with a CPU hog on the other core
(not part of the tests; docs/results.md "Soak" has the figures).

Usage (after `cargo build --workspace --release`):
    python3 bench/scripts/soak.py [--secs 3600] [--no-hog] [--json]

One `slosh run` of sec43 (TSMC + closed-form CBF, default placement: the
chain on CPU 1 at SCHED_FIFO 50) for --secs seconds of loop time: the move,
then holding the goal. A spinning hog on CPU 0 for the whole run. Every
30 s it samples each process' resident memory (VmRSS) and the run's
iceoryx2 files (in /dev/shm and /tmp/iceoryx2). Reports: cycles, deadline
misses split into the stack's and the machine's, end-to-end p50/p99/p99.99
and max, RSS of every process at the first and the last sample (growth),
the run's iceoryx2 files while it ran and after it ended (0 = cleaned up).
"""
import json
import os
import subprocess
import sys
import time

SLOSH = "target/release/slosh"
SCN = "deploy/scenarios/sec43.toml"


def rss_kib(run):
    """VmRSS of every process of the run, by program name."""
    out = {}
    pids = subprocess.run(["pgrep", "-f", "--", f"--run {run}"], capture_output=True, text=True).stdout.split()
    for pid in pids:
        try:
            with open(f"/proc/{pid}/status") as f:
                st = dict(l.split(":", 1) for l in f if ":" in l)
            name = st["Name"].strip()
            if name.startswith("slosh"):
                out[name + ("" if name not in out else f"-{pid}")] = int(st["VmRSS"].split()[0])
        except (OSError, KeyError, ValueError):
            pass
    return out


def iox_files(run):
    n, size = 0, 0
    prefix = f"slosh_{run}_"
    for d in ("/dev/shm", "/tmp/iceoryx2"):
        for root, _, files in os.walk(d):
            for f in files:
                if f.startswith(prefix) or prefix in root:
                    n += 1
                    try:
                        size += os.path.getsize(os.path.join(root, f))
                    except OSError:
                        pass
    return n, size


def main():
    a = sys.argv[1:]
    secs = float(a[a.index("--secs") + 1]) if "--secs" in a else 3600.0
    hog = "--no-hog" not in a
    run = f"soak{os.getpid()}"
    h = subprocess.Popen(["taskset", "-c", "0", "sh", "-c", "while :; do :; done"]) if hog else None
    t0 = time.time()
    samples = []
    try:
        p = subprocess.Popen([SLOSH, "run", SCN, "--cbf", "closed-form", "--duration", str(secs),
                              "--run", run, "--json", "--out", f"runs/{run}"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(min(15.0, secs / 4))
        while p.poll() is None:
            r = rss_kib(run)
            if r:
                samples.append({"t_s": round(time.time() - t0, 1), "rss_kib": r,
                                "iceoryx2_files": iox_files(run)})
            # The last sample falls within 30 s of the end.
            time.sleep(min(30.0, max(1.0, secs - (time.time() - t0) - 5.0)))
        out, err = p.communicate()
    finally:
        if h:
            h.kill()
    r = json.loads(out)
    first, last = samples[0], samples[-1]
    growth = {k: last["rss_kib"].get(k, 0) - v for k, v in first["rss_kib"].items()}
    after = iox_files(run)
    res = {
        "secs": secs,
        "hog": hog,
        "wall_s": round(time.time() - t0, 1),
        "exit": p.returncode,
        "cycles": r["cycles"],
        "misses_stack": r["misses_stack"],
        "misses_machine": r["misses_machine"],
        "latency_us": {k: r["latency_us"][k] for k in ("p50", "p99", "p9999", "max")},
        "final_error_mm": r["final_error"] * 1e3,
        "rss_kib_first": first["rss_kib"],
        "rss_kib_last": last["rss_kib"],
        "rss_growth_kib": growth,
        "rss_first_s": first["t_s"],
        "rss_last_s": last["t_s"],
        "iceoryx2_files_running": last["iceoryx2_files"][0],
        "iceoryx2_bytes_running": last["iceoryx2_files"][1],
        "iceoryx2_files_after": after[0],
        "samples": len(samples),
    }
    if "--json" in a:
        print(json.dumps(res, indent=1))
        return
    print(f"soak: {secs:.0f} s of sec43 realtime, {'CPU hog on CPU 0' if hog else 'idle'}, exit {p.returncode}")
    print(f"cycles {res['cycles']}, misses stack {res['misses_stack']} / machine {res['misses_machine']}")
    l = res["latency_us"]
    print(f"end-to-end µs: p50 {l['p50']:.1f}  p99 {l['p99']:.1f}  p99.99 {l['p9999']:.1f}  max {l['max']:.1f}")
    print(f"RSS KiB at {first['t_s']} s -> {last['t_s']} s:")
    for k, v in sorted(first["rss_kib"].items()):
        print(f"  {k:<22} {v:>8} -> {last['rss_kib'].get(k, 0):>8}  ({growth[k]:+d})")
    print(f"iceoryx2 files: {res['iceoryx2_files_running']} while running "
          f"({res['iceoryx2_bytes_running'] / 1e6:.1f} MB), {res['iceoryx2_files_after']} after")


if __name__ == "__main__":
    main()
