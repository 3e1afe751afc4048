#!/usr/bin/env python3
"""The learning curve of a `civs train` run as a Markdown table beside reference runs.

usage: scripts/validation-table.py TRAIN_DIR [REF_DIR ...]

TRAIN_DIR/learning_curve.csv has one row per checkpoint and held-out episode; each REF_DIR is a
`civs simulate` run folder (metrics.json) of the same episode with another protocol, e.g.
  civs simulate --map town01 --vehicles 200 --seed 1001 --duration 20 --protocol periodic --out runs/val/periodic-200
The last column is the mean detection over the held-out episodes minus the references' mean for
the first REF protocol: the figure the shipped checkpoint is chosen on.
"""
import csv, json, sys, collections, pathlib

run = pathlib.Path(sys.argv[1])
refs = collections.defaultdict(dict)
for d in sys.argv[2:]:
    m = json.loads((pathlib.Path(d) / "metrics.json").read_text())
    c = m.get("config", {})
    protocol = pathlib.Path(d).name.rsplit("-", 1)[0]
    refs[protocol][int(m.get("vehicles_configured", m["vehicles"]))] = m
rows = collections.defaultdict(dict)
for r in csv.DictReader(open(run / "learning_curve.csv")):
    v = int(r["episode"].split("/")[1])
    rows[int(r["checkpoint"])][v] = r
dens = sorted({v for r in rows.values() for v in r})
first = next(iter(refs), None)
print("| checkpoint | episodes | training s | ε | " + " | ".join(f"det {v} / PRR {v} / obj {v} / share {v}" for v in dens) + (f" | mean det − {first}" if first else "") + " |")
print("|---" * (4 + len(dens) + (1 if first else 0)) + "|")
for p, per in refs.items():
    cells = " | ".join(f"{per[v]['detection_ratio']:.4f} / {per[v]['packet_reception_ratio']:.3f} / {per[v]['objects_per_vehicle_per_s']:.1f} / {per[v]['transmit_share']:.3f}" for v in dens if v in per)
    print(f"| {p} | | | | {cells} |" + (" |" if first else ""))
for k in sorted(rows):
    r = rows[k]
    any_r = next(iter(r.values()))
    cells = " | ".join(f"{float(r[v]['detection_ratio']):.4f} / {float(r[v]['packet_reception_ratio']):.3f} / {float(r[v]['objects_per_vehicle_per_s']):.1f} / {float(r[v]['transmit_share']):.3f}" for v in dens)
    gain = ""
    if first:
        g = sum(float(r[v]["detection_ratio"]) - refs[first][v]["detection_ratio"] for v in dens) / len(dens)
        gain = f" | {g*100:+.2f} pts"
    print(f"| {k} | {any_r['episodes']} | {float(any_r['train_seconds']):.0f} | {float(any_r['epsilon']):.2f} | {cells}{gain} |")
