#!/usr/bin/env python3
"""Whole processes side by side: `shearlab run JOB` against two scipy RK45 scripts at the job's
tolerance, each run --repeat times with its CSV written to a file, as a user would:
`gw_scipy_plain.py` (a loop over angles, the fabric equation on plain Python lists: the script
most people would write) and `gw_scipy.py` (the same with numpy tensors). Prints the best wall
and CPU (user + sys) time of each, shearlab's CPU and wall ratio against each, the output size
and the largest relative difference between shearlab's series and each script's
(max |a - b| / max(1, |a|) over every value), so the speed is shown with the accuracy it was
bought at.

Usage: gw_vs_scipy.py SHEARLAB_BIN PYTHON_WITH_SCIPY JOB.json [--repeat N]
(`make bench-scipy` runs it on benches/gw-sweep-37x1000.json with a venv under target/.)
"""

import argparse
import csv
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def timed(cmd, out_path):
    """(wall s, cpu s) of one run of `cmd` with stdout to `out_path`."""
    with open(out_path, "wb") as out:
        start = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=out)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - start
    if status != 0:
        sys.exit(f"{cmd[0]} failed with status {status}")
    return wall, usage.ru_utime + usage.ru_stime


def largest_difference(a_path, b_path):
    with open(a_path) as fa, open(b_path) as fb:
        a, b = csv.reader(fa), csv.reader(fb)
        header_a, header_b = next(a), next(b)
        if header_a != header_b:
            sys.exit(f"the two CSVs have different columns: {header_a} vs {header_b}")
        worst, where, rows = 0.0, None, 0
        for ra, rb in zip(a, b, strict=True):
            rows += 1
            for name, x, y in zip(header_a, ra, rb, strict=True):
                if x == "" or y == "":
                    if x != y:
                        sys.exit(f"row {rows}, {name}: '{x}' vs '{y}'")
                    continue
                d = abs(float(x) - float(y)) / max(1.0, abs(float(x)))
                if d > worst:
                    worst, where = d, (ra[0], ra[1], name)
    return worst, where, rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("shearlab")
    ap.add_argument("python")
    ap.add_argument("job")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        ours, theirs = os.path.join(tmp, "shearlab.csv"), os.path.join(tmp, "scipy.csv")
        runs = {
            "shearlab run": [args.shearlab, "run", args.job],
            "scipy plain": [args.python, os.path.join(HERE, "gw_scipy_plain.py"), args.job],
            "scipy numpy": [args.python, os.path.join(HERE, "gw_scipy.py"), args.job],
        }
        best, worst = {}, {}
        for name, cmd in runs.items():
            out = os.path.join(tmp, name.replace(" ", "_") + ".csv")
            repeat = args.repeat if name == "shearlab run" else max(1, args.repeat // 5)
            times = [timed(cmd, out) for _ in range(repeat)]
            best[name] = (min(t[0] for t in times), min(t[1] for t in times), repeat)
            if name == "shearlab run":
                ours, size = out, os.path.getsize(out)
            else:
                worst[name] = largest_difference(ours, out)
    rows = next(iter(worst.values()))[2]
    print(f"job {os.path.basename(args.job)}: {rows} rows, {size / 1e6:.1f} MB of CSV")
    print(f"{'process':<14} {'runs':>4} {'wall s (best)':>14} {'cpu s (best)':>13}")
    for name, (wall, cpu, repeat) in best.items():
        print(f"{name:<14} {repeat:>4} {wall:>14.4f} {cpu:>13.4f}")
    for name, (diff, where, _) in worst.items():
        ratio_cpu = best[name][1] / best["shearlab run"][1]
        ratio_wall = best[name][0] / best["shearlab run"][0]
        print(f"against {name}: shearlab is {ratio_cpu:.0f}x faster in CPU, {ratio_wall:.0f}x in wall time; "
              f"largest relative difference {diff:.2e} (theta, strain, column = {where})")


if __name__ == "__main__":
    main()
