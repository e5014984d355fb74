#!/usr/bin/env bash
# The device check (issue 38): what a machine with a GPU says about the WGSL pipeline, in
# one short run. Full size (<= 8 min on a discrete GPU): the adapters, the pipeline's and
# the free-fall stage's parity with the CPU reference on the hardware adapter, the scene
# benchmarks with >= 1M spheres (a dense bed of 1M spheres; 150 tall-rig worlds of 7000
# spheres, 0.5 s simulated) with their stage profiles, and one quick calibration on `--backend gpu`. `--small`: the same
# steps at small sizes, one GPU run of the tiny fixture instead of the calibration
# (lavapipe in CI: tests/device_check.rs).
#
# Writes into $OUT (default target/device-check): each step's JSON and log, summary.json
# and summary.md. Exit 0 when every step ran and every check passed, 1 otherwise (the
# summary says which). Needs the gpudem binary: $GPUDEM, else target/release/gpudem.
#
#   benches/device/check.sh            # on the GPU machine
#   benches/device/check.sh --small    # anywhere, on the software adapter
set -uo pipefail
cd "$(dirname "$0")/../.."

small=0
case "${1:-}" in
    --small) small=1 ;;
    "") ;;
    *) echo "usage: $0 [--small]" >&2; exit 2 ;;
esac
BIN=${GPUDEM:-target/release/gpudem}
if [ ! -x "$BIN" ]; then
    echo "no gpudem binary at $BIN: build it (cargo build --release) or set GPUDEM" >&2
    exit 2
fi
OUT=${OUT:-target/device-check}
mkdir -p "$OUT"

if [ "$small" = 1 ]; then
    parity_args=(--clumps 60 --steps 20 --warmup 20)
    free_fall_args=(--count 2000 --steps 100)
    bench_args=(--batch 2 --sim-time 0.004)
    bed_args=(--spheres 2000 --steps 20)
else
    parity_args=()
    free_fall_args=()
    # 0.5 s simulated: the rigs have filled (1400 seeds, 7000 spheres each).
    bench_args=(--batch 150 --sim-time 0.5)
    bed_args=(--spheres 100000,1000000 --steps 200)
fi

steps=()
# step NAME CMD...: run it, keep its stdout as NAME.json and stderr as NAME.log, record
# its exit code and wall time.
step() {
    local name=$1
    shift
    local t0 t1 rc
    t0=$(date +%s%N)
    "$@" >"$OUT/$name.json" 2>"$OUT/$name.log"
    rc=$?
    t1=$(date +%s%N)
    steps+=("$name $rc $(((t1 - t0) / 1000000))")
    echo "$name: exit $rc ($(tail -c 300 "$OUT/$name.log" | tail -n 1))" >&2
}

step adapters "$BIN" adapters --json
step parity_pipeline "$BIN" parity configs/ginseng_repose.toml "${parity_args[@]}" --json
step parity_free_fall "$BIN" parity --stage free-fall "${free_fall_args[@]}" --json
step bench_bed "$BIN" bench --backend gpu "${bed_args[@]}" --json
step bench_scene "$BIN" bench --backend gpu --scene configs/ginseng_repose_tall.toml "${bench_args[@]}" --json
if [ "$small" = 1 ]; then
    # A whole calibration on lavapipe would take CI tens of minutes: one run of its rig.
    step run_gpu "$BIN" run tests/data/tiny_calibration.toml --backend gpu --json \
        --out "$OUT/run"
else
    step calibrate_gpu "$BIN" calibrate configs/ginseng_repose.toml --profile quick \
        --backend gpu --out "$OUT/calibration"
    cp "$OUT/calibration/calibration.json" "$OUT/calibrate_result.json" 2>/dev/null || true
fi

# The summary: each step's exit code and wall time, the adapter, the parity checks and
# the benchmark's throughput and stage profile.
python3 - "$OUT" "$small" "${steps[@]}" <<'EOF'
import json, sys, os
out, small, rows = sys.argv[1], sys.argv[2] == "1", sys.argv[3:]
def load(name):
    try:
        with open(os.path.join(out, name + ".json")) as f:
            return json.load(f)
    except Exception as e:
        return {"unreadable": str(e)}
steps = []
for r in rows:
    name, rc, wall = r.split(" ")
    steps.append({"step": name, "exit": int(rc), "wall_s": int(wall) / 1000.0})
adapters = load("adapters")
bench = load("bench_scene")
bed = load("bench_bed")
bench_rows = bench.get("results", []) if isinstance(bench, dict) else []
parity = {k: load(k) for k in ["parity_pipeline", "parity_free_fall"]}
summary = {
    "size": "small" if small else "full",
    "steps": steps,
    "all_passed": all(s["exit"] == 0 for s in steps),
    "adapters": adapters,
    "parity": {
        k: {
            "pass": v.get("pass"),
            "adapter": v.get("adapter"),
            "failed_checks": [c.get("quantity") for c in v.get("checks", []) if not c.get("pass")],
        }
        for k, v in parity.items()
    },
    "bench_bed": [
        {k: r.get(k) for k in ["adapter", "spheres", "steps", "seconds",
                                "sphere_steps_per_s", "stage_ms"]}
        for r in (bed.get("results", []) if isinstance(bed, dict) else [])
    ],
    "bench_scene": [
        {k: r.get(k) for k in ["adapter", "worlds", "spheres", "steps", "wall_s",
                                "sphere_steps_per_s", "stage_ms", "gpu_stage_ms"]}
        for r in bench_rows
    ],
}
with open(os.path.join(out, "summary.json"), "w") as f:
    json.dump(summary, f, indent=2)
md = [f"# gpudem device check ({summary['size']})", "",
      "| step | exit | wall s |", "| --- | --- | --- |"]
md += [f"| {s['step']} | {s['exit']} | {s['wall_s']:.1f} |" for s in steps]
for r in summary["bench_bed"]:
    md += ["", f"Bed benchmark on {r['adapter']}: {r['spheres']} spheres, {r['steps']} steps: "
           f"{r['sphere_steps_per_s']:.3e} sphere-steps/s"]
for r in summary["bench_scene"]:
    md += ["", f"Scene benchmark on {r['adapter']}: {r['worlds']} worlds, {r['spheres']} spheres, "
           f"{r['steps']} steps in {r['wall_s']:.1f} s: {r['sphere_steps_per_s']:.3e} sphere-steps/s"]
    for k, v in sorted((r.get("gpu_stage_ms") or {}).items()) if isinstance(r.get("gpu_stage_ms"), dict) else []:
        md.append(f"- {k}: {v} ms/step")
for k, v in summary["parity"].items():
    md += ["", f"{k}: pass {v['pass']} on {v['adapter']}; failed: {v['failed_checks'] or 'none'}"]
with open(os.path.join(out, "summary.md"), "w") as f:
    f.write("\n".join(md) + "\n")
print(json.dumps({"all_passed": summary["all_passed"], "steps": steps}))
EOF
for s in "${steps[@]}"; do
    set -- $s
    [ "$2" = 0 ] || exit 1
done
exit 0
