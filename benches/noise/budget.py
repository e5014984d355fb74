#!/usr/bin/env python3
"""The noise budget of the full-size repose angle (issue 35), from benches/noise/run_budget.sh's
runs: every pile (rig x seed x moment) is read by `gpudem measure-pile` with 36 side views
(azimuths k x 5 deg) in each height window, and the views' subsets give the estimators with
fewer views (4 views = azimuths 0, 45, 90, 135 deg, the config's default).

    python3 benches/noise/budget.py OUT [--gpudem target/release/gpudem] [--json FILE]

Readings are cached beside the dumps (OUT/RIG/seed_N/m36_MOMENT_LO-HI.json).

Statistics: SD = the sample SD over seeds (n - 1); its 95 % interval from the chi-square
distribution with n - 1 degrees of freedom (quantiles by the Wilson-Hilferty approximation,
within 1 % of the exact ones for n - 1 >= 5). The view-sampling part of a run's variance is
the mean over piles of (angle from V views - angle from 36 views)^2: with 36 views the
azimuthal mean is taken to be exact (neighbouring views 5 deg apart differ by 0.1-0.5 deg).
"""
import argparse
import json
import math
import os
import statistics
import subprocess
import sys

VIEWS = [1, 2, 3, 4, 6, 9, 12, 18, 36]
WINDOWS = [(0.2, 0.8), (0.35, 0.8)]
MOMENTS = ["rest", "final"]


def chi2_quantile(p, k):
    """Wilson-Hilferty: chi2_p(k) = k (1 - 2/(9k) + z_p sqrt(2/(9k)))^3."""
    z = statistics.NormalDist().inv_cdf(p)
    return k * (1 - 2 / (9 * k) + z * math.sqrt(2 / (9 * k))) ** 3


def sd_ci(values):
    n = len(values)
    s = statistics.stdev(values)
    k = n - 1
    if k < 3:
        return s, float("nan"), float("nan")
    return s, s * math.sqrt(k / chi2_quantile(0.975, k)), s * math.sqrt(k / chi2_quantile(0.025, k))


def read(gpudem, cfg, dump, window):
    tag = f"{window[0]:.2f}-{window[1]:.2f}"
    moment = os.path.basename(dump).split(".")[0]
    cache = os.path.join(os.path.dirname(dump), f"m36_{moment}_{tag}.json")
    if not os.path.exists(cache):
        out = subprocess.run(
            [gpudem, "measure-pile", dump, "--config", cfg, "--views", "36",
             "--window", f"{window[0]},{window[1]}", "--json"],
            check=True, capture_output=True, text=True).stdout
        with open(cache + ".tmp", "w") as f:
            f.write(out)
        os.replace(cache + ".tmp", cache)
    with open(cache) as f:
        return json.load(f)


def pile_figures(m):
    """One pile's estimators from its 36-view reading."""
    a = [v["angle_deg"] for v in m["views"]]
    lr = [v["left_deg"] - v["right_deg"] for v in m["views"]]
    fig = {f"v{n}": statistics.mean(a[:: 36 // n]) for n in VIEWS}
    fig["within_sd_4"] = statistics.stdev(a[::9])
    fig["within_sd_36"] = statistics.stdev(a)
    fig["left_right_half_diff_sd"] = statistics.pstdev([d / 2 for d in lr])
    fig["cone"] = m["cone"]["angle_deg"] if m.get("cone") else float("nan")
    fig["positions"] = m.get("angle_from_positions_deg") or float("nan")
    return fig


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--gpudem", default="target/release/gpudem")
    ap.add_argument("--json")
    args = ap.parse_args()
    rigs = sorted(d for d in os.listdir(args.out) if os.path.isdir(os.path.join(args.out, d)))
    table = {}
    for rig in rigs:
        cfg = os.path.join(args.out, rig + ".toml")
        seeds = sorted(
            (d for d in os.listdir(os.path.join(args.out, rig)) if d.startswith("seed_")),
            key=lambda d: int(d[5:]))
        for w in WINDOWS:
            for moment in MOMENTS:
                piles = []
                for s in seeds:
                    d = os.path.join(args.out, rig, s)
                    dump = os.path.join(d, moment + ".dump")
                    if not os.path.exists(os.path.join(d, "result.json")) or not os.path.exists(dump):
                        continue
                    with open(os.path.join(d, "result.json")) as f:
                        res = json.load(f)
                    fig = pile_figures(read(args.gpudem, cfg, dump, w))
                    fig["seed"] = int(s[5:])
                    fig["spilled"] = res.get("seeds_spilled")
                    fig["fill_height_mm"] = 1000 * res.get("fill_height_m", float("nan"))
                    fig["wall_s"] = res.get("wall_time_s")
                    piles.append(fig)
                if len(piles) >= 2:
                    table[(rig, w, moment)] = piles
    report = []
    print("| rig | window | moment | n | " + " | ".join(f"SD {v}v" for v in VIEWS) +
          " | mean 4v | mean 36v | view-sampling SD 4v | within-pile SD 4v / 36v | L-R half-diff SD | cone mean +/- SD | positions mean +/- SD |")
    print("|" + "---|" * (12 + len(VIEWS)))
    for (rig, w, moment), piles in table.items():
        n = len(piles)
        sds = {v: sd_ci([p[f"v{v}"] for p in piles]) for v in VIEWS}
        samp4 = math.sqrt(statistics.mean([(p["v4"] - p["v36"]) ** 2 for p in piles]))
        cone = [p["cone"] for p in piles if not math.isnan(p["cone"])]
        pos = [p["positions"] for p in piles if not math.isnan(p["positions"])]
        row = {
            "rig": rig, "window": list(w), "moment": moment, "runs": n,
            "seeds": [p["seed"] for p in piles],
            "sd": {str(v): {"sd": s, "ci95": [lo, hi]} for v, (s, lo, hi) in sds.items()},
            "mean_4v": statistics.mean(p["v4"] for p in piles),
            "mean_36v": statistics.mean(p["v36"] for p in piles),
            "angles_4v": [p["v4"] for p in piles],
            "angles_36v": [p["v36"] for p in piles],
            "view_sampling_sd_4v": samp4,
            "within_pile_sd_4v": statistics.mean(p["within_sd_4"] for p in piles),
            "within_pile_sd_36v": statistics.mean(p["within_sd_36"] for p in piles),
            "left_right_half_diff_sd": statistics.mean(p["left_right_half_diff_sd"] for p in piles),
            "cone": [statistics.mean(cone), statistics.stdev(cone)] if len(cone) > 1 else None,
            "positions": [statistics.mean(pos), statistics.stdev(pos)] if len(pos) > 1 else None,
            "spilled_mean": statistics.mean(p["spilled"] for p in piles),
            "wall_s_mean": statistics.mean(p["wall_s"] for p in piles),
        }
        report.append(row)
        print(f"| {rig} | {w[0]:.2f}-{w[1]:.2f} | {moment} | {n} | " +
              " | ".join(f"{sds[v][0]:.2f}" for v in VIEWS) +
              f" | {row['mean_4v']:.2f} | {row['mean_36v']:.2f} | {samp4:.2f} | "
              f"{row['within_pile_sd_4v']:.2f} / {row['within_pile_sd_36v']:.2f} | "
              f"{row['left_right_half_diff_sd']:.2f} | "
              + (f"{row['cone'][0]:.2f} +/- {row['cone'][1]:.2f}" if row["cone"] else "-") + " | "
              + (f"{row['positions'][0]:.2f} +/- {row['positions'][1]:.2f}" if row["positions"] else "-") + " |")
    # The creep between the two moments, pile by pile.
    print()
    print("| rig | window | n | creep (final - rest), 4 views: mean +/- SD | 36 views | corr(rest, final) 36v |")
    print("|---|---|---|---|---|---|")
    creep = []
    for rig in rigs:
        for w in WINDOWS:
            a, b = table.get((rig, w, "rest")), table.get((rig, w, "final"))
            if not a or not b:
                continue
            by = {p["seed"]: p for p in b}
            pairs = [(p, by[p["seed"]]) for p in a if p["seed"] in by]
            if len(pairs) < 3:
                continue
            d4 = [q["v4"] - p["v4"] for p, q in pairs]
            d36 = [q["v36"] - p["v36"] for p, q in pairs]
            x = [p["v36"] for p, _ in pairs]
            y = [q["v36"] for _, q in pairs]
            r = statistics.correlation(x, y)
            creep.append({"rig": rig, "window": list(w), "runs": len(pairs),
                          "creep_4v": [statistics.mean(d4), statistics.stdev(d4)],
                          "creep_36v": [statistics.mean(d36), statistics.stdev(d36)],
                          "corr_rest_final_36v": r})
            print(f"| {rig} | {w[0]:.2f}-{w[1]:.2f} | {len(pairs)} | {statistics.mean(d4):+.2f} +/- {statistics.stdev(d4):.2f} | "
                  f"{statistics.mean(d36):+.2f} +/- {statistics.stdev(d36):.2f} | {r:.2f} |")
    # Common random numbers: a rig run again at another design point (folder RIG_TAG) with
    # the same seeds; the pairs' correlation and the standard error of the effect with the
    # pairing (SD of the differences / sqrt n) and without it (as if the seeds differed:
    # sqrt(sd_a^2 + sd_b^2) / sqrt n).
    print()
    print("| rig | point B | moment | n | mean A | mean B | effect B - A | corr(A, B) | SE of the effect, paired | unpaired |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    crn = []
    for rig in rigs:
        for other in rigs:
            if not other.startswith(rig + "_"):
                continue
            for moment in MOMENTS:
                a, b = table.get((rig, WINDOWS[0], moment)), table.get((other, WINDOWS[0], moment))
                if not a or not b:
                    continue
                by = {p["seed"]: p for p in b}
                pairs = [(p["v4"], by[p["seed"]]["v4"]) for p in a if p["seed"] in by]
                n = len(pairs)
                if n < 3:
                    continue
                x, y = [p[0] for p in pairs], [p[1] for p in pairs]
                d = [q - p for p, q in pairs]
                r = statistics.correlation(x, y)
                se_p = statistics.stdev(d) / math.sqrt(n)
                se_u = math.sqrt(statistics.variance(x) + statistics.variance(y)) / math.sqrt(n)
                crn.append({"rig": rig, "point_b": other, "moment": moment, "runs": n,
                            "mean_a": statistics.mean(x), "mean_b": statistics.mean(y),
                            "effect": statistics.mean(d), "corr": r,
                            "se_paired": se_p, "se_unpaired": se_u})
                print(f"| {rig} | {other} | {moment} | {n} | {statistics.mean(x):.2f} | {statistics.mean(y):.2f} | "
                      f"{statistics.mean(d):+.2f} | {r:.2f} | {se_p:.2f} | {se_u:.2f} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": report, "creep": creep, "crn": crn}, f, indent=1)


if __name__ == "__main__":
    sys.exit(main())
