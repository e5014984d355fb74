#!/usr/bin/env python3
"""Table of the cross-code comparison written by run_peers.sh: per code and torsion form,
each seed's repose angle (mean of the views), angle from positions, fill bulk density and
spilled seeds, then mean +/- sd and Welch's t between the codes.

Usage: summarize.py OUT_DIR [--md]
"""
import glob
import json
import math
import os
import statistics as st
import sys

out = sys.argv[1]


def gpudem(path):
    try:
        r = json.load(open(path))
    except (OSError, ValueError):
        return "missing"
    if not r.get("valid", False):
        return None
    return dict(angle=r["repose_angle_deg"], pos=r.get("angle_from_positions_deg"),
                bulk=r["bulk_density_kg_m3"], spilled=r["seeds_spilled"], wall=r["wall_time_s"])


def liggghts(folder):
    try:
        fill, final = (json.load(open(os.path.join(folder, f"{d}.json"))) for d in ("fill", "final"))
    except (OSError, ValueError):
        return None
    wall = None
    try:
        wall = float(open(os.path.join(folder, "wall_s.txt")).read().split()[-1])
    except (OSError, ValueError, IndexError):
        pass
    return dict(angle=final["repose_angle_deg"], pos=final.get("angle_from_positions_deg"),
                bulk=fill["fill"]["bulk_density_kg_m3"], spilled=fill["fill"]["spilled"], wall=wall)


def fmt(v, d=2):
    return "-" if v is None else f"{v:.{d}f}"


def welch(a, b):
    if len(a) < 2 or len(b) < 2:
        return None
    va, vb = st.variance(a) / len(a), st.variance(b) / len(b)
    return (st.mean(a) - st.mean(b)) / math.sqrt(va + vb) if va + vb > 0 else None


rows = {}
# Variants by the tag run_peers.sh gives their folders: torsion kept / removed (CDT), and
# the EPSD law with torsion removed.
VARIANTS = {"on": "torsion_on", "off": "torsion_off", "epsd, off": "epsd_torsion_off"}
for torsion, tag in VARIANTS.items():
    for code in ("gpudem", "liggghts"):
        runs = []
        for p in sorted(glob.glob(os.path.join(out, f"{code}_{tag}_*"))):
            if code == "gpudem" and p.endswith(".json"):
                r = gpudem(p)
                if r != "missing":
                    runs.append((p, r))
            elif code == "liggghts" and os.path.isdir(p):
                runs.append((p, liggghts(p)))
        rows[(code, torsion)] = runs

print("| code | torsion | seed | angle (deg) | from positions (deg) | fill bulk (kg/m^3) | spilled | wall (s) |")
print("|---|---|---|---|---|---|---|---|")
for (code, torsion), runs in rows.items():
    for p, r in runs:
        seed = os.path.basename(p).split("_")[-1].replace(".json", "")
        if r is None:
            print(f"| {code} | {torsion} | {seed} | invalid | | | | |")
            continue
        print(f"| {code} | {torsion} | {seed} | {fmt(r['angle'])} | {fmt(r['pos'])} | {fmt(r['bulk'], 1)} | {r['spilled']} | {fmt(r['wall'], 0)} |")
print()
print("| torsion | code | n | angle mean +/- sd | bulk mean +/- sd | Welch t (angle, gpudem - LIGGGHTS) | Welch t (bulk) |")
print("|---|---|---|---|---|---|---|")
for torsion in VARIANTS:
    vals = {}
    for code in ("gpudem", "liggghts"):
        ok = [r for _, r in rows[(code, torsion)] if r]
        vals[code] = ([r["angle"] for r in ok], [r["bulk"] for r in ok])
    for code in ("gpudem", "liggghts"):
        a, b = vals[code]
        if not a:
            continue
        sd = lambda x: st.stdev(x) if len(x) > 1 else 0.0
        t_a = welch(vals["gpudem"][0], vals["liggghts"][0]) if code == "liggghts" else None
        t_b = welch(vals["gpudem"][1], vals["liggghts"][1]) if code == "liggghts" else None
        print(f"| {torsion} | {code} | {len(a)} | {st.mean(a):.2f} +/- {sd(a):.2f} | {st.mean(b):.1f} +/- {sd(b):.1f} | {fmt(t_a)} | {fmt(t_b)} |")
