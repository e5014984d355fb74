#!/usr/bin/env bash
# Which half of the sphere rig makes the codes' CDT angles differ: the pour (the packing) or
# the lift and the pile's collapse (the contact dynamics)? Each code lifts each code's
# settled fill. Per seed: both codes pour and lift as in run_peers.sh (gpudem writing its
# dumps); then gpudem lifts LIGGGHTS's fill and its own (`rig.factory.packing`), and
# LIGGGHTS lifts gpudem's fill and its own (`-var poured 0 -var packing`, from
# liggghts/dump_to_data.py). A dump holds no contact history, so a bed started from one
# re-settles a little; the restarts from each code's own fill show what that costs.
# Torsion removed, LIGGGHTS's Coulomb limit (gpudem_spheres_250_no_torsion.toml), CDT.
# Not part of CI: about 10 minutes per seed on one core.
#
# Usage: benches/peers/swap_packings.sh OUT_DIR [N_SEEDS]   (default 3)
#        python3 benches/peers/swap_packings.py OUT_DIR     (the table)
# Needs: target/release/gpudem (or GPUDEM=path), liggghts, python3.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
out="$(mkdir -p "${1:?usage: swap_packings.sh OUT_DIR [N_SEEDS]}" && cd "$1" && pwd)"
n="${2:-3}"
gpudem="${GPUDEM:-$root/target/release/gpudem}"
cfg="$here/gpudem_spheres_250_no_torsion.toml"
primes=(10007 10009 10037 10039 10061 10067 10069 10079 10091 10093)
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
density=$(awk '/^\[materials.seed\]/{m=1} m && /^density/{print $3; exit}' "$cfg")

# gpudem's config with its dumps on, from a packing when $1 names one.
gpudem_cfg() {
    local packing="$1" dest="$2"
    awk -v p="$packing" '
        { print }
        /^\[measurement\]/ { print "dumps = true" }
        /^\[rig.factory\]/ && p != "" { print "packing = \"" p "\"" }
    ' "$cfg" > "$dest"
}
gpudem_run() { # NAME SEED PACKING
    local d="$out/$1_$2"
    mkdir -p "$d"
    gpudem_cfg "$3" "$d/config.toml"
    "$gpudem" run "$d/config.toml" --backend cpu --seed "$2" --out "$d/run" --json > "$d/result.json" || true
}
liggghts_run() { # NAME SEED [DATA]
    local d="$out/$1_$2"
    mkdir -p "$d"
    python3 "$here/liggghts/make_tube_stl.py" > "$d/tube.stl"
    local extra=()
    if [ -n "${3:-}" ]; then
        python3 "$here/liggghts/dump_to_data.py" "$3" "$density" > "$d/packing.data"
        extra=(-var poured 0 -var packing packing.data)
    fi
    (cd "$d" && /usr/bin/time -f "%e" -o wall_s.txt liggghts -in "$here/liggghts/in.repose_spheres" \
        -var seed "${primes[$(($2 - 1))]}" -var torsion off -var rolling cdt -var out . "${extra[@]}" \
        > screen.txt 2>&1) || true
    for f in fill final; do
        "$gpudem" measure-pile "$d/$f.dump" --config "$cfg" --json > "$d/$f.json" || true
    done
}
for s in $(seq 1 "$n"); do
    liggghts_run liggghts_poured "$s"
    gpudem_run gpudem_poured "$s" ""
    gpudem_run gpudem_from_liggghts "$s" "$out/liggghts_poured_$s/fill.dump"
    gpudem_run gpudem_from_gpudem "$s" "$out/gpudem_poured_$s/run/fill.dump"
    liggghts_run liggghts_from_gpudem "$s" "$out/gpudem_poured_$s/run/fill.dump"
    liggghts_run liggghts_from_liggghts "$s" "$out/liggghts_poured_$s/fill.dump"
done
