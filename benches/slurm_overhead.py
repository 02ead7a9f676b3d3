#!/usr/bin/env python3
"""The Slurm executor's overhead: the same small DEM sweep through `shearlab serve` with the
local executor and with `--executor slurm` on the single-node cluster of .ci/slurm-up.sh.

Usage: python3 benches/slurm_overhead.py target/release/shearlab [--repeat 3] [--poll-ms 1000]

Prints, per executor: submission to first stored point, submission to succeeded; and for
Slurm, per task: the track's own run time (done.json) and the overhead beyond it — for a
preshear, sbatch to the server seeing it end, less its run (scheduling, process start and
exit, detection by a poll); for a branch, its preshear's end (as seen) to its own, less its
run (dependency release, scheduling, start, detection) — and the ingestion latency (the last
branch sample committed to the job seen succeeded: the last poll, storing, the final report
from the checkpoints). Standard library only.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request

SPEC = {
    "kind": "dem",
    "phi": 0.4,
    "protocol": {"preshear": {"strain": 0.5}, "theta_deg": [0, 90], "strain": 0.5},
    "dem": {"n": 60, "replicas": 2, "output_every_strain": 0.05, "checkpoint_every_strain": 0.1},
}


def call(base, path, body=None):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(base + path, data=data, method="POST" if body else "GET")
    req.add_header("content-type", "application/json")
    with urllib.request.urlopen(req) as r:
        return json.load(r)


def serve(binary, tmp, env):
    e = dict(os.environ, RUST_LOG="warn", **env)
    p = subprocess.Popen(
        [binary, "serve", "--addr", "127.0.0.1:0", "--db", f"sqlite://{tmp}/db/s.db"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=e, text=True)
    line = p.stdout.readline().strip()
    return p, line.removeprefix("listening on ")


def one_run(base):
    t0 = time.monotonic()
    job = call(base, "/api/v1/jobs?dedup=false", SPEC)
    first = None
    while True:
        j = call(base, f"/api/v1/jobs/{job['id']}")
        now = time.monotonic()
        if first is None and j["points"] > 0:
            first = now - t0
        if j["status"] in ("succeeded", "failed", "cancelled"):
            assert j["status"] == "succeeded", j
            return job["id"], first, now - t0, time.time()
        time.sleep(0.02)


def main():
    a = argparse.ArgumentParser()
    a.add_argument("binary")
    a.add_argument("--repeat", type=int, default=3)
    a.add_argument("--poll-ms", type=int, default=1000)
    args = a.parse_args()
    tracks = SPEC["dem"]["replicas"] * (1 + len(SPEC["protocol"]["theta_deg"]))
    print(f"DEM sweep: n = 60, 2 replicas, 2 angles, preshear 0.5 + 2 x 0.5 strain: {tracks} tracks")
    for executor in ("local", "slurm"):
        with tempfile.TemporaryDirectory() as tmp:
            env = {}
            if executor == "slurm":
                env = {"SHEARLAB_EXECUTOR": "slurm", "SHEARLAB_SLURM_DIR": f"{tmp}/shared",
                       "SHEARLAB_SLURM_LOCAL_BELOW": "0", "SHEARLAB_SLURM_POLL_MS": str(args.poll_ms)}
            p, base = serve(args.binary, tmp, env)
            try:
                firsts, totals, branch, runs, rests, ingest = [], [], [], [], [], []
                for _ in range(args.repeat):
                    jid, first, total, end_wall = one_run(base)
                    firsts.append(first)
                    totals.append(total)
                    if executor != "slurm":
                        continue
                    prov = call(base, f"/api/v1/jobs/{jid}/provenance")
                    last_commit = 0.0
                    pre_end = {t["track"].split("/")[0]: t["ended_at"] for t in prov["slurm"]
                               if "angle" not in t["track"]}
                    for t in prov["slurm"]:
                        d = f"{tmp}/shared/jobs/{jid}/tracks/{t['track']}"
                        done = json.load(open(f"{d}/done.json"))
                        runs.append(done["wall_s"])
                        if "angle" in t["track"]:
                            # From its preshear's end (as seen) to its own end, less its run.
                            since = pre_end[t["track"].split("/")[0]]
                            branch.append((t["ended_at"] - since) / 1e3 - done["wall_s"])
                            last_commit = max(last_commit, os.path.getmtime(f"{d}/committed"))
                        else:
                            rests.append((t["ended_at"] - t["submitted_at"]) / 1e3 - done["wall_s"])
                    ingest.append(end_wall - last_commit)
                med = statistics.median
                print(f"{executor:5}: first point {med(firsts):6.2f} s, total {med(totals):6.2f} s "
                      f"(median of {args.repeat})")
                if executor == "slurm":
                    print(f"       per task: track run {med(runs):.2f} s; overhead beyond it: preshear "
                          f"{med(rests):.2f} s (sbatch to its end seen), branch {med(branch):.2f} s "
                          f"(its preshear's end seen to its own; poll {args.poll_ms} ms)")
                    print(f"       ingestion: last sample committed to job succeeded {med(ingest):.2f} s")
            finally:
                p.kill()
                p.wait()


if __name__ == "__main__":
    sys.exit(main())
