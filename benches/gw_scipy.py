#!/usr/bin/env python3
"""The GW shear-rotation sweep done the way a rheologist would script it: numpy for the
tensors, scipy's RK45 at rtol = atol = 1e-10 for the fabric equation, CSV on stdout with the
columns of `shearlab run` (core columns, the two empty error columns, the fabric), numbers in
Python's shortest round-trip form.

Usage: gw_scipy.py JOB.json > out.csv     (a `kind: gw` job with `preshear: "steady"` and a
linear output grid of `output.points` steps from 0 to `protocol.strain`).

It is the reference for `benches/gw-vs-scipy.sh`, which runs it and `shearlab run` on the same
job as whole processes and prints both times and the largest difference between their series.
The equations are those of docs/gw-model.md (Gillissen & Wilson, PRE 98, 033119, 2018), written
here independently of src/model/.
"""

import json
import sys

import numpy as np
from scipy.integrate import solve_ivp

I3 = np.eye(3)


def closure(a, m):
    """<nnnn>:M, Hinch & Leal weak-flow form (linear in A), for symmetric M."""
    tr_a, tr_m = np.trace(a), np.trace(m)
    return (-tr_a / 35.0) * (tr_m * I3 + 2.0 * m) + (
        np.sum(a * m) * I3 + tr_m * a + 2.0 * (a @ m + m @ a)
    ) / 7.0


def main():
    job = json.load(open(sys.argv[1]))
    p = {"alpha0": 2.4, "chi0": 2.3, "beta": 7.0, "phi_rcp": 0.65, "phi_j": 0.58}
    p.update(job.get("gw", {}))
    phi = job["phi"]
    beta = p["beta"]
    thetas = job["protocol"]["theta_deg"]
    strain = job["protocol"]["strain"]
    points = job["output"]["points"]
    tol = job.get("tolerance", 1e-10)

    alpha = p["alpha0"] / (1.0 - phi / p["phi_rcp"]) ** 2
    xi_j = p["phi_j"] * (213 * beta**2 - 234 * beta + 2080) / (15 * (9 * beta**2 + 54 * beta + 416))

    # Simple shear along e1 with gradient e2 (rate normalised) and its parts.
    L = np.zeros((3, 3))
    L[0, 1] = 1.0
    E = 0.5 * (L + L.T)
    w, v = np.linalg.eigh(E)
    Ee = sum(w[k] * np.outer(v[:, k], v[:, k]) for k in range(3) if w[k] > 0)
    Ec = sum(w[k] * np.outer(v[:, k], v[:, k]) for k in range(3) if w[k] < 0)
    norm_ec = np.sqrt(np.sum(Ec * Ec))
    association = (phi / 15.0) * (2.0 * Ec + np.trace(Ec) * I3)

    def rhs(_, y):
        a = y.reshape(3, 3)
        da = L @ a + a @ L.T - 2.0 * closure(a, E) - beta * (closure(a, Ee) + association)
        return da.ravel()

    # Steady preshear (closed form of the model's steady simple shear).
    D = 9 * beta**2 + 54 * beta + 416
    a_ss = np.zeros((3, 3))
    a_ss[0, 0] = phi * (129 * beta**2 - 374 * beta + 3256) / (15 * D)
    a_ss[1, 1] = phi * (129 * beta**2 + 410 * beta + 904) / (15 * D)
    a_ss[2, 2] = phi * (87 * beta**2 + 564 * beta + 820) / (15 * D)
    a_ss[0, 1] = a_ss[1, 0] = -28 * beta * phi * (beta - 3) / (5 * D)

    gammas = np.linspace(0.0, strain, points + 1)
    out = sys.stdout
    cols = "theta_deg,strain,eta12,eta32,eta12_h,eta12_c,eta32_h,eta32_c,xi"
    out.write(cols + ",eta12_err,eta32_err,a11,a22,a33,a12,a13,a23\n")
    for theta_deg in thetas:
        t = np.radians(theta_deg)
        # New axes: e1' = cos t e1 - sin t e3, e3' = sin t e1 + cos t e3.
        R = np.array([[np.cos(t), 0.0, -np.sin(t)], [0.0, 1.0, 0.0], [np.sin(t), 0.0, np.cos(t)]])
        a0 = R @ a_ss @ R.T
        sol = solve_ivp(rhs, (0.0, strain), a0.ravel(), method="RK45", t_eval=gammas,
                        rtol=tol, atol=tol)
        if not sol.success:
            sys.exit(f"theta_deg={theta_deg}: {sol.message}")
        rows = []
        for k, g in enumerate(sol.t):
            a = sol.y[:, k].reshape(3, 3)
            xi = -np.sum(a * Ec) / norm_ec
            chi = p["chi0"] / (1.0 - xi / xi_j) ** 2
            sh = alpha * closure(a, E)
            sc = chi * closure(a, Ec)
            e12h, e32h = sh[0, 1] + 1.0, sh[2, 1]
            e12c, e32c = sc[0, 1], sc[2, 1]
            vals = (theta_deg, g, e12h + e12c, e32h + e32c, e12h, e12c, e32h, e32c, xi)
            fab = (a[0, 0], a[1, 1], a[2, 2], a[0, 1], a[0, 2], a[1, 2])
            rows.append(",".join(map(repr, map(float, vals))) + ",,," + ",".join(map(repr, map(float, fab))))
        out.write("\n".join(rows) + "\n")


if __name__ == "__main__":
    main()
