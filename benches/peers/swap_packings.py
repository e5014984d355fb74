#!/usr/bin/env python3
"""Table of swap_packings.sh: the repose angle (mean of the views) and the fill bulk density
of each code lifting each code's fill, per seed, with mean +/- sd and Welch's t between the
two codes lifting the same fills.

Usage: swap_packings.py OUT_DIR
"""
import glob
import json
import math
import os
import statistics as st
import sys

out = sys.argv[1]
CASES = [("gpudem", "gpudem_poured"), ("LIGGGHTS", "liggghts_poured"),
         ("gpudem", "gpudem_from_gpudem"), ("LIGGGHTS", "liggghts_from_gpudem"),
         ("gpudem", "gpudem_from_liggghts"), ("LIGGGHTS", "liggghts_from_liggghts")]


def reading(name, d):
    try:
        if name.startswith("gpudem"):
            r = json.load(open(os.path.join(d, "result.json")))
            if not r.get("valid", False):
                return None
            return r["repose_angle_deg"], r["bulk_density_kg_m3"]
        fill, final = (json.load(open(os.path.join(d, f"{x}.json"))) for x in ("fill", "final"))
        return final["repose_angle_deg"], fill["fill"]["bulk_density_kg_m3"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def welch(a, b):
    if len(a) < 2 or len(b) < 2:
        return float("nan")
    va, vb = st.variance(a) / len(a), st.variance(b) / len(b)
    return (st.mean(a) - st.mean(b)) / math.sqrt(va + vb) if va + vb > 0 else float("nan")


rows = {}
print("| code lifting | fill from | angles (deg) | mean +/- sd | bulk (kg/m^3) | mean +/- sd |")
print("|---|---|---|---|---|---|")
for code, name in CASES:
    got = []
    for d in sorted(glob.glob(os.path.join(out, name + "_*")), key=lambda p: int(p.rsplit("_", 1)[1])):
        r = reading(name, d)
        if r is not None and r[0] is not None:
            got.append(r)
    rows[name] = got
    src = "its own pour" if name.endswith("poured") else \
        {"gpudem": "gpudem's fill", "liggghts": "LIGGGHTS's fill"}[name.split("_from_")[1]]
    if not got:
        print(f"| {code} | {src} | - | - | - | - |")
        continue
    a, b = [g[0] for g in got], [g[1] for g in got]
    sd = lambda v: st.stdev(v) if len(v) > 1 else float("nan")
    print(f"| {code} | {src} | {', '.join(f'{x:.2f}' for x in a)} | {st.mean(a):.2f} +/- {sd(a):.2f} "
          f"| {', '.join(f'{x:.1f}' for x in b)} | {st.mean(b):.1f} +/- {sd(b):.1f} |")
print()
for g, l, what in [("gpudem_poured", "liggghts_poured", "own pours"),
                   ("gpudem_from_gpudem", "liggghts_from_gpudem", "gpudem's fills"),
                   ("gpudem_from_liggghts", "liggghts_from_liggghts", "LIGGGHTS's fills")]:
    a, b = [x[0] for x in rows[g]], [x[0] for x in rows[l]]
    if a and b:
        print(f"{what}: gpudem - LIGGGHTS = {st.mean(a) - st.mean(b):+.2f} deg (Welch t = {welch(a, b):.2f})")
