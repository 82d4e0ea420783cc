#!/usr/bin/env python3
"""End-to-end latency with the EtherCAT exchange inside the chain, on the
virtual rig (deploy/profiles/virtual-rig.toml: slosh-drive-sim on a veth
pair in a namespace), against the simulated plant, idle and with a CPU hog
on the core that does not carry the chain (docs/results.md, "EtherCAT on
the virtual rig").

Usage (as root, after `cargo build --workspace --release`):
    sudo python3 bench/scripts/ethercat_latency.py [--runs 3] [--json] [--old-plant PATH]

--old-plant adds a case "ethercat-old": the same run with another build's
slosh-plant (the rest of the stack this one's), interleaved with the others,
to compare two bridges in the same minutes.

Each run is deploy/scenarios/sec42-out.toml (one 0.8 m move in 1 s of Section
4.2's container, R = 60 mm, h = 160 mm) under LQR, 3000 cycles at 1 kHz. The cases alternate within
each round (sim idle, ethercat idle, sim hog, ethercat hog), so each sees
the same minutes of this VM's noise. Reported per case, over its runs: the
end-to-end chain latency, the bridge's exchange (the EtherCAT round trip
over the veth pair, its own hop), the plant's compute, deadline misses,
bad exchanges and late answers, and where the drive says the container
ended.
"""
import json
import os
import subprocess
import sys
import tempfile

SLOSH = "target/release/slosh"
PROFILE = "deploy/profiles/virtual-rig.toml"
SCENARIO = "deploy/scenarios/sec42-out.toml"


def old_bins(tmp, plant):
    """A bin dir: this build's binaries, `plant` as slosh-plant."""
    d = os.path.join(tmp, "old-bin")
    os.makedirs(d, exist_ok=True)
    here = os.path.dirname(os.path.abspath(SLOSH))
    for b in os.listdir(here):
        src = os.path.join(here, b)
        if b.startswith("slosh") and os.path.isfile(src) and os.access(src, os.X_OK):
            os.symlink(os.path.abspath(plant) if b == "slosh-plant" else src, os.path.join(d, b))
    return d


def run(case, hog, tmp, i, bins=None):
    out = os.path.join(tmp, f"{case}-{'hog' if hog else 'idle'}-{i}")
    scn = SCENARIO
    args = [SLOSH, "run", scn, "--controller", "lqr", "--json", "--out", out,
            "--run", f"ecl{os.getpid()}{i}"]
    if case.startswith("ethercat"):
        args += ["--profile", PROFILE]
    if case == "ethercat-old":
        args += ["--bin-dir", bins]
    h = None
    if hog:
        h = subprocess.Popen(["taskset", "-c", "0", "sh", "-c", "while :; do :; done"])
    try:
        p = subprocess.run(args, capture_output=True, text=True, timeout=180)
    finally:
        if h:
            h.kill()
            h.wait()
    r = json.loads(p.stdout)
    drive = None
    if case.startswith("ethercat"):
        with open(os.path.join(out, "drive.json")) as f:
            drive = json.load(f)
    return r, drive, p.returncode


def main():
    runs = 3
    if "--runs" in sys.argv:
        runs = int(sys.argv[sys.argv.index("--runs") + 1])
    if os.geteuid() != 0:
        sys.exit("ethercat_latency.py: needs root (the virtual rig's namespace and raw sockets)")
    tmp = tempfile.mkdtemp(prefix="slosh-ecl-")
    kinds = ["sim", "ethercat"]
    bins = None
    if "--old-plant" in sys.argv:
        bins = old_bins(tmp, sys.argv[sys.argv.index("--old-plant") + 1])
        kinds.append("ethercat-old")
    cases = [(c, hog) for hog in (False, True) for c in kinds]
    res = {k: [] for k in cases}
    for i in range(runs):
        for c, hog in cases:
            res[(c, hog)].append(run(c, hog, tmp, i, bins))
    table = []
    for (c, hog), rs in res.items():
        row = {"case": c, "load": "hog" if hog else "idle", "runs": len(rs)}
        pick = lambda f: [f(r, d) for r, d, _ in rs]
        row["e2e_p50_us"] = pick(lambda r, d: r["latency_us"]["p50"])
        row["e2e_p99_us"] = pick(lambda r, d: r["latency_us"]["p99"])
        row["e2e_max_us"] = pick(lambda r, d: r["latency_us"]["max"])
        row["plant_p99_us"] = pick(lambda r, d: r["compute_us"]["plant"]["p99"])
        row["misses_stack"] = pick(lambda r, d: r["misses_stack"])
        row["misses_machine"] = pick(lambda r, d: r["misses_machine"])
        row["exit"] = [code for _, _, code in rs]
        if c.startswith("ethercat"):
            ex = lambda k: pick(lambda r, d: r["bridge_exchange_us"][k])
            row["exchange_p50_us"] = ex("p50")
            row["exchange_p99_us"] = ex("p99")
            row["exchange_p999_us"] = ex("p999")
            row["exchange_max_us"] = ex("max")
            row["bad_exchanges"] = pick(lambda r, d: r["bridge"]["drive"]["bad_exchanges"])
            row["late_answers"] = pick(lambda r, d: r["bridge"]["drive"]["late_answers"])
            row["drive_x0_err_mm"] = pick(lambda r, d: round(abs(d["x0"] - 0.8) * 1e3, 4))
        table.append(row)
    if "--json" in sys.argv:
        print(json.dumps(table, indent=1))
        return
    fmt = lambda v: "/".join(f"{x:.0f}" if isinstance(x, float) and x >= 10 else str(x) for x in v)
    keys = [k for k in table[1].keys()]
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for row in table:
        print("| " + " | ".join(fmt(row[k]) if isinstance(row.get(k), list) else str(row.get(k, "")) for k in keys) + " |")


if __name__ == "__main__":
    main()
