#!/usr/bin/env python3
"""The ETSI protocols before and after issue 12, on town02 at every density.

Runs `civs simulate` for etsi, etsi-lookahead and etsi-dcc at 50, 100, 150 and 200 connected
vehicles, each with the rules as they were before issue 12 (`before.toml`: raw detections, no
pedestrian/cyclist group, no staggered starts, the sensor-information container only in CPMs
sent anyway, the age rule at 1.1 s — `EtsiConfig::before_issue_12` in host-sim) and as they are
now (the defaults), and each of those with both detection readings: the paper's per-tick one
(`metrics.window_ticks = 1`) and the 1 s-memory one (`window_ticks = 10`). The metrics' memory
changes no decision, so the two readings of a cell share every CPM.

Writes OUT/SUMMARY.md (the table) and OUT/summary.csv. Usage:

    cargo build --release -p civs-sim --bin civs
    python3 scripts/etsi_before_after.py [--duration 160] [--seed 1] [--out runs/etsi-before-after]
"""

import argparse
import csv
import json
import os
import subprocess
import sys

BEFORE = """\
# The ETSI rules as host-sim ran them before issue 12 (EtsiConfig::before_issue_12).
[etsi]
objects = "detections"
vru_group = false
stagger = false
sensor_info = "with-other-cpm"
max_object_age_ms = 1100
"""

PROTOCOLS = ["etsi", "etsi-lookahead", "etsi-dcc"]
DENSITIES = [50, 100, 150, 200]


def run(civs, out_dir, protocol, vehicles, variant_file, window, args):
    metrics = os.path.join(out_dir, "metrics.json")
    if not os.path.exists(metrics):
        cmd = [
            civs, "simulate", "--map", "town02", "--vehicles", str(vehicles),
            "--duration", str(args.duration), "--protocol", protocol, "--seed", str(args.seed),
            "--out", out_dir, "--quiet", "--config", variant_file,
        ]
        subprocess.run(cmd, check=True)
    with open(metrics) as f:
        return json.load(f)


def metric(m, key):
    # metrics.json nests the summary under "summary" in some versions; accept both.
    s = m.get("summary", m)
    return s.get(key)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--civs", default="target/release/civs")
    p.add_argument("--duration", type=int, default=160)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", default="runs/etsi-before-after")
    p.add_argument("--densities", default=",".join(map(str, DENSITIES)))
    args = p.parse_args()
    os.makedirs(args.out, exist_ok=True)
    densities = [int(d) for d in args.densities.split(",")]

    files = {}
    for variant, base in [("before", BEFORE), ("after", "")]:
        for window in (1, 10):
            path = os.path.join(args.out, f"{variant}-w{window}.toml")
            with open(path, "w") as f:
                f.write(base + f"\n[metrics]\nwindow_ticks = {window}\n")
            files[(variant, window)] = path

    rows = []
    for protocol in PROTOCOLS:
        for vehicles in densities:
            for variant in ("before", "after"):
                got = {}
                for window in (1, 10):
                    d = os.path.join(args.out, f"{protocol}-{vehicles}-{variant}-w{window}")
                    got[window] = run(args.civs, d, protocol, vehicles, files[(variant, window)],
                                      window, args)
                m = got[10]
                rows.append({
                    "protocol": protocol,
                    "vehicles": vehicles,
                    "rules": variant,
                    "objects_per_vehicle_per_s": metric(m, "objects_per_vehicle_per_s"),
                    "cpms_per_vehicle_per_s": metric(m, "cpms_per_vehicle_per_s"),
                    "packet_reception_ratio": metric(m, "packet_reception_ratio"),
                    "detection_ratio_per_tick": metric(got[1], "detection_ratio"),
                    # Once the simulator reports the 1 s-memory reading under its own key
                    # (`detection_ratio_tracked`), take it; until then it is `detection_ratio`
                    # of the window_ticks = 10 run.
                    "detection_ratio_tracked": metric(m, "detection_ratio_tracked")
                    or metric(m, "detection_ratio"),
                    "channel_load": metric(m, "channel_load"),
                })
                print(rows[-1], file=sys.stderr)

    keys = list(rows[0].keys())
    with open(os.path.join(args.out, "summary.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)

    def cell(v):
        return f"{v:.3f}" if isinstance(v, float) else str(v)

    with open(os.path.join(args.out, "SUMMARY.md"), "w") as f:
        f.write(f"town02, {args.duration} s, seed {args.seed}; `before` = the rules before "
                "issue 12 (raw detections, no group, no stagger, container with other CPMs, "
                "age rule 1.1 s); detection_ratio_per_tick: `metrics.window_ticks = 1`, "
                "detection_ratio_tracked: `window_ticks = 10` (1 s memory).\n\n")
        f.write("| " + " | ".join(keys) + " |\n")
        f.write("|" + "---|" * len(keys) + "\n")
        for r in rows:
            f.write("| " + " | ".join(cell(r[k]) for k in keys) + " |\n")
    print(open(os.path.join(args.out, "SUMMARY.md")).read())


if __name__ == "__main__":
    main()
