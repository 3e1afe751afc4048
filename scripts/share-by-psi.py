#!/usr/bin/env python3
"""drl's Transmit share per density and network-load level ψ, from a `civs reproduce` folder.

    python3 scripts/share-by-psi.py runs/reproduce

Reads DIR/runs/drl-<vehicles>-seed<seed>/metrics.json (the shipped model's runs, not the
checkpoints') and prints a Markdown table: per density, for ψ = 1..5, the share of vehicle-ticks
at that level and the share of those that sent a CPM (micro-averaged over the seeds: each seed's
share weighted by its vehicle-ticks at that level).
"""
import json
import re
import sys
from collections import defaultdict
from pathlib import Path

out = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/reproduce")
runs = sorted((out / "runs").glob("drl-*-seed*"))
pattern = re.compile(r"drl-(\d+)-seed(\d+)$")
ticks = defaultdict(lambda: [0.0] * 5)  # vehicle-ticks at each level, per density
sent = defaultdict(lambda: [0.0] * 5)  # of which sent a CPM
seeds = defaultdict(set)
for run in runs:
    m = pattern.match(run.name)
    if not m:
        continue  # a checkpoint's run
    vehicles, seed = int(m.group(1)), int(m.group(2))
    metrics = json.loads((run / "metrics.json").read_text())
    total = metrics["vehicle_seconds"] * 10  # vehicle-ticks (0.1 s each)
    for level, (share, tx) in enumerate(zip(metrics["psi_distribution"], metrics["transmit_share_by_psi"])):
        n = share * total
        ticks[vehicles][level] += n
        sent[vehicles][level] += n * (tx or 0.0)
    seeds[vehicles].add(seed)
if not ticks:
    sys.exit(f"share-by-psi: no drl-<vehicles>-seed<seed> runs under {out}/runs")
print("| vehicles (seeds) | " + " | ".join(f"ψ {k}: ticks / Transmit" for k in range(1, 6)) + " |")
print("|---|" + "---|" * 5)
for vehicles in sorted(ticks):
    all_ticks = sum(ticks[vehicles])
    cells = []
    for level in range(5):
        n = ticks[vehicles][level]
        cells.append("–" if n == 0 else f"{n / all_ticks:.3f} / {sent[vehicles][level] / n:.3f}")
    print(f"| {vehicles} ({len(seeds[vehicles])}) | " + " | ".join(cells) + " |")
