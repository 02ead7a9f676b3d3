#!/usr/bin/env python3
"""A large experiment upload under load: its cost, and what it does to another lab.

Usage: python3 benches/upload_load.py target/release/shearlab [--rows 1999900]

Starts `shearlab serve --auth token` on a fresh database with two labs, writes a rheometer
CSV of --rows rows after the rotation (time in ms, forces in mN, as short as an instrument
writes them; 100 preshear rows before), uploads it as lab alpha while lab beta submits a
small model job every 100 ms, and prints: the file's size, the upload's wall time, the
server's peak resident memory (VmHWM, before and after), each of beta's answers (status and
time), and the database's growth over the file's size. Standard library only.
"""

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request

ETA0, AREA, RATE, STRAIN = 38.4, 1.2e-3, 0.4, 8.0

EXPERIMENT = {
    "kind": "experiment", "phi": 0.45, "label": "upload bench",
    "protocol": {"preshear": {"strain": 10.0}, "theta_deg": [0.0], "strain": STRAIN, "rate": RATE},
    "instrument": {"plate_area_m2": AREA},
    "sample": {"eta0_pa_s": ETA0, "particle_diameter_m": 40e-6, "fluid": "PEG-PPG",
               "temperature_c": 25.0},
    "operator": "bench", "date": "2026-12-16",
}

SMALL = {"kind": "gw", "phi": 0.5,
         "protocol": {"preshear": {"strain": 5.0}, "theta_deg": [0, 90], "strain": 2.0},
         "output": {"points": 20}}


def request(base, path, token, body=None, content_type="application/json", timeout=600):
    data = body if isinstance(body, (bytes, type(None))) else json.dumps(body).encode()
    req = urllib.request.Request(base + path, data=data, method="POST" if data else "GET")
    req.add_header("content-type", content_type)
    req.add_header("authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return r.status, json.load(r)
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"null")


def admin(binary, db, *args):
    out = subprocess.run([binary, "admin", "--db", db, *args], check=True,
                         capture_output=True, text=True).stdout
    return out


def token(binary, db, lab):
    admin(binary, db, "create-lab", lab)
    out = admin(binary, db, "create-token", "--lab", lab, "--scope", "write",
                "--rate-per-minute", "100000", "--max-active-jobs", "100000",
                "--upload-bytes-per-day", str(1 << 40))
    return re.search(r"shl_[A-Za-z0-9_]+", out).group(0)


def csv(rows):
    """Time in ms (0.01 ms apart over the protocol's 20 s), F_parallel in mN with 3 digits,
    F_perp 0: about 16 bytes a row, so that 2e6 rows fit the 32 MiB upload limit."""
    f = lambda eta: eta * ETA0 * AREA * RATE * 1e3
    out = ["time,F_parallel,F_perp\nms,mN,mN\n"]
    for k in range(100):
        out.append(f"{-2000 + 20 * k},{f(1.0):.3g},0\n")
    end_ms = STRAIN / RATE * 1e3
    for k in range(rows):
        t = end_ms * k / rows
        g = RATE * t / 1e3
        e12 = 1.0 - 0.6 * pow(2.718281828, -g / 0.3) + 0.01 * ((k * 7919 % 101) / 101)
        # 0.01 ms apart: 7 digits tell 2e6 times apart; the normal force is not recorded.
        out.append(f"{t:.2f}".rstrip("0").rstrip(".") + f",{f(e12):.3g},0\n")
    return "".join(out).encode()


def vm(pid, key):
    with open(f"/proc/{pid}/status") as s:
        for line in s:
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    return 0


def cpu_s(pid):
    """User + system CPU time of a process, seconds."""
    with open(f"/proc/{pid}/stat") as s:
        fields = s.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def db_bytes(path):
    return sum(os.path.getsize(os.path.join(path, f)) for f in os.listdir(path))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("binary")
    ap.add_argument("--rows", type=int, default=1_999_900)  # + 100 preshear: 2e6, the limit
    ap.add_argument("--phases", action="store_true",
                    help="print the server's peak memory after each phase of the upload")
    a = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="upload-bench-")
    db = f"sqlite://{tmp}/db/s.db"
    os.makedirs(f"{tmp}/db")
    body = csv(a.rows)
    log = open(f"{tmp}/server.log", "w+")
    server = subprocess.Popen(
        [a.binary, "serve", "--addr", "127.0.0.1:0", "--db", db, "--auth", "token",
         "--workers", "1"],
        stdout=subprocess.PIPE, stderr=log if a.phases else subprocess.DEVNULL, text=True,
        env=dict(os.environ, RUST_LOG="warn,shearlab::upload_memory=debug" if a.phases
                 else "warn"))
    base = server.stdout.readline().strip().removeprefix("listening on ")
    try:
        # The server made the database; the admin CLI works beside it.
        alpha, beta = token(a.binary, db, "alpha"), token(a.binary, db, "beta")
        st, job = request(base, "/api/v1/jobs?dedup=false", alpha, EXPERIMENT)
        assert st == 201, job
        time.sleep(0.5)
        rss0 = vm(server.pid, "VmHWM")
        db0 = db_bytes(f"{tmp}/db")
        answers, done = [], threading.Event()

        def other_lab():
            while not done.is_set():
                t0 = time.monotonic()
                st, _ = request(base, "/api/v1/jobs?dedup=false", beta, SMALL, timeout=60)
                answers.append((st, time.monotonic() - t0))
                time.sleep(0.1)

        th = threading.Thread(target=other_lab)
        th.start()
        cpu0 = cpu_s(server.pid)
        t0 = time.monotonic()
        st, up = request(base, f"/api/v1/jobs/{job['id']}/data", alpha, body, "text/csv")
        wall = time.monotonic() - t0
        cpu1 = cpu_s(server.pid)
        load = os.getloadavg()
        done.set()
        th.join()
        rss1 = vm(server.pid, "VmHWM")
        grown = db_bytes(f"{tmp}/db") - db0
    finally:
        server.terminate()
        server.wait()
    print(f"file: {a.rows} rows after the rotation, {len(body)} bytes "
          f"({len(body) / (a.rows + 100):.1f} bytes a row)")
    print(f"upload: status {st}, {wall:.2f} s, points {up.get('job', {}).get('points')}"
          if st == 201 else f"upload: status {st}: {up}")
    print(f"server CPU during the upload: {cpu1 - cpu0:.2f} s (the other lab's requests "
          f"included); load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print(f"server peak RSS: {rss0 / 2**20:.0f} MiB before, {rss1 / 2**20:.0f} MiB after the upload")
    if a.phases:
        log.seek(0)
        for line in log:
            m = re.search(r'phase="?([^"]*?)"? vm_hwm_mib=Some\((\d+)\)', line)
            if m:
                print(f"  after {m.group(1)}: VmHWM {m.group(2)} MiB")
    print(f"database grew by {grown} bytes ({grown / len(body):.2f}x the file; "
          "files on disk, write-ahead log included)")
    statuses = sorted({s for s, _ in answers})
    worst = max((t for _, t in answers), default=float("nan"))
    print(f"other lab: {len(answers)} submissions during the upload, statuses {statuses}, "
          f"slowest answer {worst:.3f} s")
    ok = st == 201 and rss1 < 2**30 and wall < 10 and statuses == [201] and worst < 1
    print("targets (< 1 GiB, < 10 s, every other submission 201 in < 1 s):",
          "met" if ok else "NOT met")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
