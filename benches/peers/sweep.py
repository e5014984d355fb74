#!/usr/bin/env python3
"""Sweep one config over cohesion energy densities, rolling laws and seeds with
`gpudem run --json`, and print the angle and bulk density per point (mean +/- sd over
the seeds) with a text chart of the angle against k. Not part of CI.

    python3 benches/peers/sweep.py CONFIG OUT [--k 0,5e4,1e5,2e5,3e5] [--seeds 1,2,3]
        [--laws constant_directional_torque,elastic_plastic_spring_dashpot]
        [--fraction 0.2] [--jobs 2] [--backend cpu]

Each point's config is CONFIG with [effects.cohesion] and the rolling law replaced (and
`time_step_rayleigh_fraction` when --fraction is given), written under OUT; each run's
result.json goes to OUT/<law>/k=<k>/seed=<s>/. A run that stopped unfinished (its
`valid` false) is listed and left out of the means. Runs already done are read back,
not rerun.
"""
import argparse
import concurrent.futures as cf
import json
import os
import re
import statistics
import subprocess
import sys

BIN = os.path.join(os.path.dirname(__file__), "..", "..", "target", "release", "gpudem")


def point_config(text, k, law, fraction):
    text = re.sub(r'(?m)^model = "[a-z_]+"', f'model = "{law}"', text, count=1)
    coh = (
        "[effects.cohesion]\n"
        f"enabled = {'true' if k > 0 else 'false'}\n"
        'law = "linear_jkr"\n'
        f"energy_density = {k:.6g}\n"
    )
    text, n = re.subn(r"(?ms)^\[effects\.cohesion\]\n.*?(?=^\[)", coh + "\n", text, count=1)
    if n != 1:
        sys.exit("the config has no [effects.cohesion] table followed by another table")
    if fraction is not None:
        text = re.sub(
            r"(?m)^time_step_rayleigh_fraction = .*$",
            f"time_step_rayleigh_fraction = {fraction}",
            text,
            count=1,
        )
    return text


def run_one(cfg_path, out, seed, backend):
    res = os.path.join(out, "result.json")
    if not os.path.exists(res):
        os.makedirs(out, exist_ok=True)
        p = subprocess.run(
            [BIN, "run", cfg_path, "--seed", str(seed), "--backend", backend, "--out", out, "--json"],
            capture_output=True,
            text=True,
        )
        if not os.path.exists(res):
            return {"valid": False, "stop_reason": (p.stderr or p.stdout).strip()[-300:]}
    with open(res) as f:
        return json.load(f)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("config")
    ap.add_argument("out")
    ap.add_argument("--k", default="0,5e4,1e5,2e5,3e5")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--laws", default="constant_directional_torque,elastic_plastic_spring_dashpot")
    ap.add_argument("--fraction", type=float, default=None)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--backend", default="cpu")
    a = ap.parse_args()
    base = open(a.config).read()
    ks = [float(x) for x in a.k.split(",")]
    seeds = [int(x) for x in a.seeds.split(",")]
    laws = a.laws.split(",")
    jobs = {}
    with cf.ThreadPoolExecutor(a.jobs) as ex:
        for law in laws:
            for k in ks:
                d = os.path.join(a.out, law, f"k={k:g}")
                os.makedirs(d, exist_ok=True)
                cfg = os.path.join(d, "config.toml")
                with open(cfg, "w") as f:
                    f.write(point_config(base, k, law, a.fraction))
                for s in seeds:
                    jobs[(law, k, s)] = ex.submit(run_one, cfg, os.path.join(d, f"seed={s}"), s, a.backend)
        results = {key: fut.result() for key, fut in jobs.items()}
    print(f"{'law':32} {'k J/m^3':>8} {'angle deg (per seed)':40} {'mean +/- sd':>14} {'bulk kg/m^3':>14} invalid")
    rows = []
    for law in laws:
        for k in ks:
            ok = [(s, results[(law, k, s)]) for s in seeds if results[(law, k, s)].get("valid")]
            bad = [s for s in seeds if not results[(law, k, s)].get("valid")]
            ang = [r["repose_angle_deg"] for _, r in ok]
            bulk = [r["bulk_density_kg_m3"] for _, r in ok]
            m = statistics.mean(ang) if ang else float("nan")
            sd = statistics.stdev(ang) if len(ang) > 1 else float("nan")
            bm = statistics.mean(bulk) if bulk else float("nan")
            bs = statistics.stdev(bulk) if len(bulk) > 1 else float("nan")
            per = ", ".join(f"{x:.1f}" for x in ang)
            print(f"{law:32} {k:8.3g} {per:40} {m:6.1f} +/- {sd:4.1f} {bm:6.0f} +/- {bs:3.0f} {bad}")
            for s in bad:
                r = results[(law, k, s)]
                print(f"    seed {s}: {r.get('reason') or r.get('stop_reason', '?')}")
            rows.append((law, k, m, sd))
    print("\nangle against k (each # is 1 deg above 20 deg; | marks +/- 1 sd):")
    for law, k, m, sd in rows:
        if m != m:
            print(f"{law[:4]} {k:8.3g} (no valid run)")
            continue
        bar = "#" * max(0, int(round(m - 20)))
        print(f"{law[:4]} {k:8.3g} {bar:<30} {m:.1f} +/- {sd:.1f}")


if __name__ == "__main__":
    main()
