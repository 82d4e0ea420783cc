#!/usr/bin/env python3
"""Regenerate the README's Table 4.2 / 4.3 style tables from `slosh sim --json`.

Usage (after `cargo build --release --workspace`):
    python3 bench/scripts/tables.py sec43   # Table 4.2: four controllers on sec43
    python3 bench/scripts/tables.py sec44   # Table 4.3: TSMC, TSMC-CBF, LMPC on sec44
Prints Markdown to stdout; every number comes from a run made now.
"""
import json
import subprocess
import sys

RUNS = {
    "sec43": [("TSMC", ["--controller", "tsmc", "--cbf", "none"]),
              ("LMPC", ["--controller", "lmpc", "--cbf", "none"]),
              ("SMC", ["--controller", "smc", "--cbf", "none"]),
              ("LQR", ["--controller", "lqr", "--cbf", "none"])],
    "sec44": [("TSMC (no CBF)", ["--controller", "tsmc", "--cbf", "none"]),
              ("TSMC-CBF closed form", ["--controller", "tsmc", "--cbf", "closed-form"]),
              ("TSMC-CBF QP", ["--controller", "tsmc", "--cbf", "qp"]),
              ("LMPC (hard η̄)", ["--controller", "lmpc", "--cbf", "none"]),
              ("LMPC + CBF QP", ["--controller", "lmpc", "--cbf", "qp"])],
}
NAMES = [("x1", "x_n (x1)"), ("y1", "y_n (y1)"), ("x0", "x_0"), ("y0", "y_0")]


def sci(v):
    m, e = f"{v:.4e}".split("e")
    return f"{m}×10^{int(e)}"


def main():
    scen = sys.argv[1] if len(sys.argv) > 1 else "sec43"
    results = []
    for label, args in RUNS[scen]:
        # Exit 3 (a limit broken, e.g. TSMC without the CBF on sec44) is a
        # result for the table; anything else is a failure.
        p = subprocess.run(["target/release/slosh", "sim", f"deploy/scenarios/{scen}.toml", *args,
                            "--json"], capture_output=True, text=True)
        if p.returncode not in (0, 3):
            sys.exit(f"{label}: exit {p.returncode}: {p.stderr.strip()}")
        out = p.stdout
        results.append((label, json.loads(out)))
    print("| Output | Strategy | ISE | ITSE | IAE | ITAE |")
    print("|---|---|---|---|---|---|")
    for key, name in NAMES:
        for label, r in results:
            i = r["indices"][key]
            print(f"| {name} | {label} | {sci(i['ise'])} | {sci(i['itse'])} | {sci(i['iae'])} | {sci(i['itae'])} |")
    print()
    print("| Strategy | max η̄ (mm) | η̄ max (mm) | time above (s) | final error (mm) | residual η̄ (mm) "
          "| filter modified / refused cycles | steps | wall (ms) | peak RSS (MB) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for label, r in results:
        print(f"| {label} | {r['max_eta']*1e3:.3f} | {r['eta_max']*1e3:.1f} | {r['violation_s']:.3f} "
              f"| {r['final_error']*1e3:.3f} | {r['residual_eta']*1e3:.3f} "
              f"| {r['modified_cycles']} / {r['refused_cycles']} | {r['steps']} | {r['wall_ms']:.1f} "
              f"| {r['peak_rss_kb']/1024:.1f} |")


if __name__ == "__main__":
    main()
