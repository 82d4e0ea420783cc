#!/usr/bin/env python3
"""The plant's safe stop under a silent safety filter: η̄ peak and where the
container ended (docs/results.md, "The plant's safe stop").

Usage (after `cargo build --workspace --release`; root for the virtual rig):
    sudo python3 bench/scripts/safe_stop.py [--runs 1] [--rig] [--json]
        [--old-bin-dir DIR] [--delays 0.35,0.4,0.45,0.5,0.6,0.7]

Per run of sec42-out (realtime, LQR): SIGKILL of slosh-safety DELAY s after
it started, so the plant's own ZV-shaped stop brakes the container from
wherever the move was (the cycle is reported as `stop_at`). With
`--old-bin-dir` another build's process binaries run the same kill,
interleaved with this build's; with `--rig` every case also runs on the
virtual rig (deploy/profiles/virtual-rig.toml).
"""
import json
import os
import signal
import subprocess
import sys
import time

SLOSH = "target/release/slosh"
SCN = "deploy/scenarios/sec42-out.toml"
RIG = "deploy/profiles/virtual-rig.toml"


def arg(name, default):
    return sys.argv[sys.argv.index(name) + 1] if name in sys.argv else default


def safety_pid(launcher, timeout=60):
    t0 = time.time()
    while time.time() - t0 < timeout:
        out = subprocess.run(["ps", "-o", "pid=,comm=", "--ppid", str(launcher)],
                             capture_output=True, text=True).stdout
        for line in out.splitlines():
            pid, comm = line.split(None, 1)
            if comm.strip() == "slosh-safety":
                return int(pid)
        time.sleep(0.01)
    raise RuntimeError("slosh-safety did not start")


def one(build, bins, rig, delay, i):
    out = f"runs/safe-stop-{os.getpid()}-{i}"
    args = [SLOSH, "run", SCN, "--controller", "lqr", "--json", "--no-probe",
            "--out", out, "--run", f"ss{os.getpid()}{i}"]
    if rig:
        args += ["--profile", RIG]
    if bins:
        args += ["--bin-dir", bins]
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    victim = safety_pid(p.pid)
    time.sleep(delay)
    os.kill(victim, signal.SIGKILL)
    stdout, stderr = p.communicate(timeout=180)
    try:
        r = json.loads(stdout)
    except json.JSONDecodeError:
        raise RuntimeError(f"run {i} (exit {p.returncode}): {stderr.strip()[-400:]}")
    return {
        "build": build, "plant": "rig" if rig else "sim", "delay_s": delay,
        "exit": p.returncode, "stop_at": r.get("safe_stop_from"),
        "max_eta_mm": r["max_eta"] * 1e3, "eta_max_mm": r["eta_max"] * 1e3,
        "x0_final_m": r["x_final"][2], "v0_final": r["v_final"][0],
    }


def main():
    runs = int(arg("--runs", "1"))
    delays = [float(d) for d in arg("--delays", "0.35,0.4,0.45,0.5,0.6,0.7").split(",")]
    builds = [("this", None)]
    if "--old-bin-dir" in sys.argv:
        builds.append(("old", arg("--old-bin-dir", None)))
    plants = [False, True] if "--rig" in sys.argv else [False]
    rows, i = [], 0
    for _ in range(runs):
        for delay in delays:
            for rig in plants:
                for build, bins in builds:
                    row = one(build, bins, rig, delay, i)
                    i += 1
                    rows.append(row)
                    if "--json" not in sys.argv:
                        print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                       for k, v in row.items()), flush=True)
    if "--json" in sys.argv:
        print(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
