#!/usr/bin/env python3
"""Independent CasADi/IPOPT solve of the thesis' time-optimal problem
(2.62)-(2.68) on the Table 4.1 scenario, to compare its solve time and T*
with the Rust/clarabel planner (shared/plan/src/timeopt.rs; docs/results.md,
"Time-optimal planner").

Same problem as our planner with the limits at the nodes only: per axis the
flat output z (2.39) with piecewise-constant snap s_k on N segments of
h = T/N, the chain of four integrators discretised exactly (2.63),
z⁽ʲ⁾(k+1) = Σ_{i=j..3} h^(i-j)/(i-j)! z⁽ⁱ⁾(k) + h^(4-j)/(4-j)! s_k (direct
multiple shooting, all nodes are variables); minimise T subject to
rest at both ends (z = start/goal, ż = z̈ = z⁽³⁾ = 0, and u = 0: s = 0 on the
first and last segment), |u_i| ≤ u_max,i at both one-sided values of every
node, u = z̈ + (2ζ/ω) z⁽³⁾ + s/ω²; |q̇0,i| ≤ v_max,i at interior nodes,
q̇0 = ż + (2ζ/ω) z̈ + z⁽³⁾/ω²; and the η̄ cone |z̈| ≤ ω² r(1 + βr²/12),
r = η̄max/eta_gain (FlatModel::v_bound), at interior nodes. No obstacles
((2.65)-(2.68) are not needed for Table 4.1).

Each repeat builds the NLP afresh (SX graph + nlpsol) and solves it from
the same initial guess: the (2.58) rest-to-rest polynomial on the straight
line over T0, T0 the planner's bang-bang estimate. The result is checked in
numpy by propagating the returned snaps from the start through the exact chain.

    python3 bench/scripts/casadi_table41.py [--n 200] [--repeats 5] [--json]
"""
import argparse
import json
import math
import pathlib
import sys
import time
import tomllib

try:
    import casadi as ca
    import numpy as np
except ImportError as e:
    sys.exit(f"error: {e.name} is not installed: pip install casadi")

ROOT = pathlib.Path(__file__).resolve().parents[2]
RUST_T_NODES = 6.00992  # our planner, table41, N = 200, limits at nodes only (docs/results.md)
R2R = [0.0] * 5 + [126.0, -420.0, 540.0, -315.0, 70.0]  # (2.58), ascending powers of τ


def model(path):
    """Scenario and model constants from (2.2)-(2.4), (2.16) as slosh-model computes them."""
    s = tomllib.loads(path.read_text())
    if s.get("obstacles"):
        sys.exit(f"error: {path}: obstacles are not supported by this script")
    m = s["model"]
    r, h, g, xi = m["radius"], m["fill_height"], m["g"], m["xi11"]
    th = math.tanh(xi * h / r)
    omega = math.sqrt(g * xi / r * th)
    zeta = m.get("zeta_override")
    if zeta is None:  # (2.4)
        zeta = 2.89 / math.pi * math.sqrt(m["viscosity"] / (r**1.5 * math.sqrt(g)))
    beta = omega**4 / g**2
    eta_gain = 2.0 * xi * th / (xi * xi - 1.0)  # ξ² h m1/(m_F R) with m1 of (2.2)
    rr = s["limits"]["eta_max"] / eta_gain
    lim = s["limits"]
    return dict(name=s.get("name"), start=[s["start"]["x"], s["start"]["y"]],
                goal=[s["goal"]["x"], s["goal"]["y"]],
                omega=omega, zeta=zeta, beta=beta, eta_gain=eta_gain, eta_max=lim["eta_max"],
                vb=rr * (1.0 + beta * rr * rr / 12.0), u_max=lim["u_max"], v_max=lim["v_max"])


def step(z, s, h):
    """Exact ZOH step of the chain: z = [z, ż, z̈, z⁽³⁾] (rows), s the snap."""
    f = math.factorial
    return [sum(h ** (i - j) / f(i - j) * z[i] for i in range(j, 4)) + h ** (4 - j) / f(4 - j) * s
            for j in range(4)]


def setup(p, n):
    """Scales, T0 and the initial guess (scaled variables) for N = n."""
    d = math.dist(p["start"], p["goal"])
    w2 = p["omega"] ** 2
    a = min(w2 * p["vb"], max(p["u_max"]))
    sc = [d, math.sqrt(d * a), a, a * p["omega"], a * w2]
    a_eff = min(w2 * p["vb"], min(p["u_max"]))  # first_t_guess of timeopt.rs
    vmin = min(p["v_max"])
    t_move = 2 * math.sqrt(d / a_eff) if math.sqrt(d * a_eff) <= vmin else d / vmin + vmin / a_eff
    t0 = t_move + 2 * math.pi / p["omega"]
    poly = np.polynomial.Polynomial(R2R)
    tau, mid = np.linspace(0, 1, n + 1), (np.arange(n) + 0.5) / n
    z = np.zeros((8, n + 1))
    s = np.zeros((2, n))
    for ax in range(2):
        dz = p["goal"][ax] - p["start"][ax]
        for j in range(4):
            z[4 * ax + j] = (p["start"][ax] if j == 0 else 0) + dz * poly.deriv(j)(tau) / t0**j / sc[j]
        s[ax, 1:-1] = dz * poly.deriv(4)(mid[1:-1]) / t0**4 / sc[4]
    return sc, t0, np.concatenate([[t0], z.ravel("F"), s.ravel("F")])


def build(p, n, sc):
    """The NLP (nlpsol, IPOPT) and its bounds; x = [T, vec(Z) (8 × N+1), vec(S) (2 × N)]."""
    T, Z, S = ca.SX.sym("T"), ca.SX.sym("Z", 8, n + 1), ca.SX.sym("S", 2, n)
    h, c1, c2 = T / n, 2 * p["zeta"] / p["omega"], 1 / p["omega"] ** 2
    w2vb = p["omega"] ** 2 * p["vb"]
    zs = [[sc[j] * Z[4 * ax + j, :] for j in range(4)] for ax in range(2)]
    g, lo, hi = [], [], []

    def add(e, lb, ub):
        g.append(ca.vec(e.T))
        lo.extend([lb] * e.numel())
        hi.extend([ub] * e.numel())

    for ax in range(2):
        z, s = zs[ax], sc[4] * S[ax, :]
        nxt = step([zj[:, :-1] for zj in z], s, h)
        for j in range(4):
            add((z[j][:, 1:] - nxt[j]) / sc[j], 0.0, 0.0)
        um = p["u_max"][ax]
        add((z[2][:, :-1] + c1 * z[3][:, :-1] + c2 * s) / um, -1.0, 1.0)  # u at τ = 0
        add((z[2][:, 1:] + c1 * z[3][:, 1:] + c2 * s) / um, -1.0, 1.0)  # u at τ = h
        add((z[1][:, 1:-1] + c1 * z[2][:, 1:-1] + c2 * z[3][:, 1:-1]) / p["v_max"][ax], -1.0, 1.0)
    add((zs[0][2][:, 1:-1] ** 2 + zs[1][2][:, 1:-1] ** 2) / w2vb**2, -ca.inf, 1.0)
    x = ca.vertcat(T, ca.vec(Z), ca.vec(S))
    zlo, zhi = np.full((8, n + 1), -np.inf), np.full((8, n + 1), np.inf)
    for ax in range(2):  # rest at both ends
        zlo[4 * ax:4 * ax + 4, 0] = zhi[4 * ax:4 * ax + 4, 0] = [p["start"][ax] / sc[0], 0, 0, 0]
        zlo[4 * ax:4 * ax + 4, -1] = zhi[4 * ax:4 * ax + 4, -1] = [p["goal"][ax] / sc[0], 0, 0, 0]
    slo, shi = np.full((2, n), -np.inf), np.full((2, n), np.inf)
    slo[:, [0, -1]] = shi[:, [0, -1]] = 0.0  # u = 0 at both ends
    lbx = np.concatenate([[0.1], zlo.ravel("F"), slo.ravel("F")])
    ubx = np.concatenate([[np.inf], zhi.ravel("F"), shi.ravel("F")])
    opts = {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "linear_solver": "mumps"}}
    solver = ca.nlpsol("to", "ipopt", {"x": x, "f": T, "g": ca.vertcat(*g)}, opts)
    return solver, dict(lbx=lbx, ubx=ubx, lbg=np.array(lo), ubg=np.array(hi))


def check(p, n, sc, xopt):
    """Propagate the snaps in numpy from rest at the start; worst excess of each constraint (SI)."""
    t = xopt[0]
    s = xopt[1 + 8 * (n + 1):].reshape(2, n, order="F") * sc[4]
    c1, c2 = 2 * p["zeta"] / p["omega"], 1 / p["omega"] ** 2
    zz = np.zeros((2, 4, n + 1))
    for ax in range(2):
        zz[ax, :, 0] = [p["start"][ax], 0, 0, 0]
        for k in range(n):
            zz[ax, :, k + 1] = step(zz[ax, :, k], s[ax, k], t / n)
    end = max(abs(zz[ax, :, -1] - [p["goal"][ax], 0, 0, 0]).max() for ax in range(2))
    u = np.concatenate([zz[:, 2, :-1] + c1 * zz[:, 3, :-1] + c2 * s,  # both one-sided values
                        zz[:, 2, 1:] + c1 * zz[:, 3, 1:] + c2 * s], axis=1)
    qd = zz[:, 1] + c1 * zz[:, 2] + c2 * zz[:, 3]
    v = -zz[:, 2] * c2  # (2.41); x1 from the cubic v = x1 + β/6 x1³ (2.32)
    k = math.sqrt(p["beta"] / 2)  # Cardano as FlatModel::cubic_inv, then one Newton step
    x1 = 2 / k * np.sinh(np.arcsinh(1.5 * v * k) / 3)
    x1 -= (x1 + p["beta"] / 6 * x1**3 - v) / (1 + p["beta"] / 2 * x1**2)
    eta = p["eta_gain"] * np.hypot(x1[0], x1[1])
    exc = dict(boundary=end, u=(abs(u) - np.array(p["u_max"])[:, None]).max(),
               qdot=(abs(qd) - np.array(p["v_max"])[:, None]).max(), eta=eta.max() - p["eta_max"])
    return {k: max(float(e), 0.0) for k, e in exc.items()}, float(eta.max())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", type=pathlib.Path, default=ROOT / "deploy/scenarios/table41.toml")
    ap.add_argument("--n", type=int, default=200, help="segments N (default 200)")
    ap.add_argument("--repeats", type=int, default=5, help="fresh build + solve repeats (default 5)")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    a = ap.parse_args()
    if a.repeats < 1 or a.n < 4:
        ap.error("--repeats must be >= 1 and --n >= 4")
    p = model(a.scenario)
    sc, t0, x0 = setup(p, a.n)
    build_ms, solve_ms = [], []
    for _ in range(a.repeats):
        t_a = time.perf_counter()
        solver, bounds = build(p, a.n, sc)
        t_b = time.perf_counter()
        res = solver(x0=x0, **bounds)
        t_c = time.perf_counter()
        build_ms.append((t_b - t_a) * 1e3)
        solve_ms.append((t_c - t_b) * 1e3)
    st = solver.stats()
    xopt = np.array(res["x"]).ravel()
    viol, eta_peak = check(p, a.n, sc, xopt)
    p90 = sorted(solve_ms)[math.ceil(0.9 * len(solve_ms)) - 1]  # nearest rank: the max for K < 10
    ref = RUST_T_NODES if a.n == 200 and p["name"] == "table41" else None
    t_star = float(xopt[0])
    out = dict(casadi=ca.__version__, solver="ipopt", linear_solver="mumps", n=a.n,
               limits="nodes only", repeats=a.repeats, timing="fresh NLP build + solve per repeat, same x0",
               t0_s=t0, t_star_s=t_star,
               rust_nodes_only_s=ref, t_star_minus_rust_s=None if ref is None else t_star - ref,
               status=st["return_status"], success=bool(st["success"]), iterations=int(st["iter_count"]),
               solve_ms_median=float(np.median(solve_ms)), solve_ms_p90=p90,
               solve_ms_all=[round(x, 1) for x in solve_ms], build_ms_median=float(np.median(build_ms)),
               nlp_eval_ms_last=1e3 * sum(v for k, v in st.items() if k.startswith("t_wall_nlp")),
               eta_peak_mm=1e3 * eta_peak, max_violation=max(viol.values()), violations_si=viol)
    if a.json:
        print(json.dumps(out))
    else:
        for k in ("casadi", "n", "limits", "timing", "t_star_s", "t_star_minus_rust_s", "status",
                  "iterations", "solve_ms_median", "solve_ms_p90", "solve_ms_all", "build_ms_median",
                  "eta_peak_mm", "max_violation"):
            print(f"{k:28s} {out[k]}")
    sys.exit(0 if st["success"] else 1)


if __name__ == "__main__":
    main()
