#!/usr/bin/env python3
"""Side by side: calibrations (calibration.json and runs.jsonl in each OUT folder), one
column each: method, design points, runs, run minutes, wall time, verification per
response (mean +/- sd, 95 % CI, whether it holds the measured value), the calibrated
parameters and their 95 % intervals where the method gives them (bayes: the posterior's
credible interval; the paper's chain gives none).

    benches/calibration/compare.py OUT_A OUT_B [...] [--json]
"""
import json
import sys
from pathlib import Path


def load(out):
    out = Path(out)
    cal = json.loads((out / "calibration.json").read_text())
    recs = [json.loads(l) for l in (out / "runs.jsonl").read_text().splitlines() if l.strip()]
    done = [r for r in recs if r.get("error") is None]
    points = sum(1 for r in done if not r["stage"].endswith("_bulk"))
    run_s = sum(r["wall_s"] for r in recs)
    wall = None
    log = out.parent / (out.name + ".log")
    if log.exists():
        for line in log.read_text().splitlines():
            if line.startswith("rc="):
                wall = float(line.split("wall=")[1])
    return {
        "folder": str(out),
        "method": cal.get("method", "paper"),
        "design_points": points,
        "runs": len(done),
        "failed_runs": len(recs) - len(done),
        "run_core_minutes": run_s / 60.0,
        "wall_s": wall if wall is not None else cal["wall_time_s"],
        "verification": cal["verification"]["responses"],
        "final_parameters": cal["final_parameters"],
        "posterior": (cal.get("posterior") or {}).get("parameters", {}),
        "warnings": len(cal["warnings"]),
        "checks": len(cal["evidence"]),
    }


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    if not args:
        sys.exit(__doc__)
    cols = [load(a) for a in args]
    if "--json" in sys.argv:
        print(json.dumps(cols, indent=1))
        return
    head = "| | " + " | ".join(c["method"] for c in cols) + " |"
    print(head)
    print("|---" * (len(cols) + 1) + "|")
    row = lambda name, f: print(f"| {name} | " + " | ".join(f(c) for c in cols) + " |")
    row("design points (runs, failed)", lambda c: f"{c['design_points']} ({c['runs']}, {c['failed_runs']})")
    row("run time, core-minutes", lambda c: f"{c['run_core_minutes']:.1f}")
    row("wall time", lambda c: f"{c['wall_s'] / 60:.1f} min")
    row("evidence checks passed", lambda c: f"{c['checks'] - c['warnings']} of {c['checks']}")
    for k, r in enumerate(cols[0]["verification"]):
        name = r["response"]

        def ver(c, name=name):
            v = next(x for x in c["verification"] if x["response"] == name)
            return (
                f"{v['mean']:.2f} +/- {v['sd']:.2f} ({v['runs']} runs), CI [{v['ci95'][0]:.2f}, {v['ci95'][1]:.2f}] "
                + ("holds" if v["ci95_contains_measured"] else "**misses**")
                + f" {v['measured']}"
            )

        row(f"verification: {name}", ver)
    params = sorted({p for c in cols for p in c["final_parameters"]})
    for p in params:
        def par(c, p=p):
            v = c["final_parameters"].get(p)
            s = "-" if v is None else f"{v:.4g}"
            m = c["posterior"].get(p)
            if m:
                s += f" [{m['q025']:.4g}, {m['q975']:.4g}] (width {m['q975'] - m['q025']:.3g})"
            return s

        row(p, par)


if __name__ == "__main__":
    main()
