#!/usr/bin/env python3
"""The GW shear-rotation sweep as a plain script: a loop over the angles, each angle one
`scipy.integrate.solve_ivp(method="RK45", rtol=1e-10, atol=1e-10, t_eval=output strains)`,
the fabric equation written out plainly on nested Python lists (no numpy tensor algebra), the
CSV written row by row with the `csv` module. This is the script a rheologist would most
likely write first; `gw_scipy.py` is the same computation with numpy tensors.

Usage: gw_scipy_plain.py JOB.json > out.csv   (a `kind: gw` job with `preshear: "steady"`
and a linear output grid of `output.points` steps from 0 to `protocol.strain`).

The equations are those of docs/gw-model.md (Gillissen & Wilson, PRE 98, 033119, 2018),
written here independently of src/model/ and of gw_scipy.py's numpy form; the columns are
those of `shearlab run` (the two error columns empty), numbers in Python's shortest
round-trip form.
"""

import csv
import json
import math
import sys

from scipy.integrate import solve_ivp

R3 = range(3)


def matmul(x, y):
    return [[sum(x[i][k] * y[k][j] for k in R3) for j in R3] for i in R3]


def trace(x):
    return x[0][0] + x[1][1] + x[2][2]


def closure(a, m):
    """<nnnn>:M in the Hinch & Leal weak-flow form (linear in A), for symmetric M."""
    tr_a, tr_m = trace(a), trace(m)
    am, ma = matmul(a, m), matmul(m, a)
    a_dot_m = sum(a[i][j] * m[i][j] for i in R3 for j in R3)
    out = [[0.0] * 3 for _ in R3]
    for i in R3:
        for j in R3:
            delta = 1.0 if i == j else 0.0
            out[i][j] = (-tr_a / 35.0) * (tr_m * delta + 2.0 * m[i][j]) + (
                a_dot_m * delta + tr_m * a[i][j] + 2.0 * (am[i][j] + ma[i][j])
            ) / 7.0
    return out


def main():
    with open(sys.argv[1]) as f:
        job = json.load(f)
    p = {"alpha0": 2.4, "chi0": 2.3, "beta": 7.0, "phi_rcp": 0.65, "phi_j": 0.58}
    p.update(job.get("gw", {}))
    phi, beta = job["phi"], p["beta"]
    strain, points = job["protocol"]["strain"], job["output"]["points"]
    tol = job.get("tolerance", 1e-10)
    alpha = p["alpha0"] / (1.0 - phi / p["phi_rcp"]) ** 2
    xi_j = p["phi_j"] * (213 * beta**2 - 234 * beta + 2080) / (15 * (9 * beta**2 + 54 * beta + 416))

    # Simple shear u = y e1 (rate 1). E = (L + Lᵀ)/2 has eigenvalues ±1/2 along (e1 ± e2)/√2:
    # its extensional part Ee and compressional part Ec, by hand.
    L = [[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    E = [[0.0, 0.5, 0.0], [0.5, 0.0, 0.0], [0.0, 0.0, 0.0]]
    Ee = [[0.25, 0.25, 0.0], [0.25, 0.25, 0.0], [0.0, 0.0, 0.0]]
    Ec = [[-0.25, 0.25, 0.0], [0.25, -0.25, 0.0], [0.0, 0.0, 0.0]]
    norm_ec = math.sqrt(sum(Ec[i][j] ** 2 for i in R3 for j in R3))
    tr_ec = trace(Ec)
    association = [[(phi / 15.0) * (2.0 * Ec[i][j] + (tr_ec if i == j else 0.0)) for j in R3] for i in R3]

    def rhs(_, y):
        a = [[y[3 * i + j] for j in R3] for i in R3]
        la = matmul(L, a)
        cE, cEe = closure(a, E), closure(a, Ee)
        return [
            la[i][j] + la[j][i] - 2.0 * cE[i][j] - beta * (cEe[i][j] + association[i][j])
            for i in R3
            for j in R3
        ]

    # The steady state of simple shear (closed form of the model).
    D = 9 * beta**2 + 54 * beta + 416
    a_ss = [[0.0] * 3 for _ in R3]
    a_ss[0][0] = phi * (129 * beta**2 - 374 * beta + 3256) / (15 * D)
    a_ss[1][1] = phi * (129 * beta**2 + 410 * beta + 904) / (15 * D)
    a_ss[2][2] = phi * (87 * beta**2 + 564 * beta + 820) / (15 * D)
    a_ss[0][1] = a_ss[1][0] = -28 * beta * phi * (beta - 3) / (5 * D)

    strains = [strain * k / points for k in range(points + 1)]
    out = csv.writer(sys.stdout, lineterminator="\n")
    out.writerow("theta_deg,strain,eta12,eta32,eta12_h,eta12_c,eta32_h,eta32_c,xi,"
                 "eta12_err,eta32_err,a11,a22,a33,a12,a13,a23".split(","))
    for theta_deg in job["protocol"]["theta_deg"]:
        t = math.radians(theta_deg)
        c, s = math.cos(t), math.sin(t)
        # The flow turned by θ about the gradient axis: e1' = c e1 - s e3, e3' = s e1 + c e3.
        R = [[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]]
        Rt = [[R[j][i] for j in R3] for i in R3]
        a0 = matmul(matmul(R, a_ss), Rt)
        sol = solve_ivp(rhs, (0.0, strain), [a0[i][j] for i in R3 for j in R3],
                        method="RK45", t_eval=strains, rtol=tol, atol=tol)
        if not sol.success:
            sys.exit(f"theta_deg={theta_deg}: {sol.message}")
        for k, g in enumerate(sol.t):
            a = [[float(sol.y[3 * i + j][k]) for j in R3] for i in R3]
            xi = -sum(a[i][j] * Ec[i][j] for i in R3 for j in R3) / norm_ec
            chi = p["chi0"] / (1.0 - xi / xi_j) ** 2
            sh, sc = closure(a, E), closure(a, Ec)
            e12h, e32h = alpha * sh[0][1] + 1.0, alpha * sh[2][1]
            e12c, e32c = chi * sc[0][1], chi * sc[2][1]
            out.writerow([repr(float(v)) for v in (theta_deg, g, e12h + e12c, e32h + e32c,
                          e12h, e12c, e32h, e32c, xi)] + ["", ""] +
                         [repr(v) for v in (a[0][0], a[1][1], a[2][2], a[0][1], a[0][2], a[1][2])])


if __name__ == "__main__":
    main()
