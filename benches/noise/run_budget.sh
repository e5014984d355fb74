#!/usr/bin/env bash
# The noise budget's runs (issue 35): the full-size lifting-cylinder test with the config's
# Table 14 values on three rigs, SEEDS seeds each, every pile dumped as it came to rest
# (rest.dump) and after a hold (final.dump), for benches/noise/budget.py to read.
#
#   benches/noise/run_budget.sh OUT [SEEDS] [JOBS]     (default 12 seeds, 2 runs at a time)
#
# Rigs (all but the rig as in configs/ginseng_repose.toml):
#   overflow  the 98 mm cylinder filled with 1400 seeds: the fill overflows and spills
#   tall      a 180 mm cylinder that holds all 1400 seeds (nothing spills)
#   rim       the 98 mm cylinder with 822 seeds: 1400 x 84 / 143 cm^3, the bore's volume
#             at the measured bulk density, so the fill reaches about the rim
# HOLD (default 1.0 s) is simulation.pile_hold_time; RIGS picks a subset ("overflow tall").
# SET="PATH=VALUE ..." runs every rig with those `gpudem run --set` changes, into RIG$TAG
# (common random numbers: the same seeds at another design point, e.g.
# SET="interactions.seed_seed.rolling_friction=0.56" TAG=_G056 RIGS=rim).
set -euo pipefail
out=${1:?usage: run_budget.sh OUT [SEEDS] [JOBS]}
seeds=${2:-12}
jobs=${3:-2}
hold=${HOLD:-1.0}
rigs=${RIGS:-"overflow tall rim"}
set_args=""
for a in ${SET:-}; do set_args="$set_args --set $a"; done
tag=${TAG:-}
[ -n "${SET:-}" ] && [ -z "$tag" ] && { echo "SET needs a TAG (the runs' folder suffix)" >&2; exit 2; }
gpudem=${GPUDEM:-target/release/gpudem}
base=${BASE:-configs/ginseng_repose.toml}
mkdir -p "$out"
for rig in $rigs; do
  cfg="$out/$rig$tag.toml"
  case $rig in
    overflow) sed -e 's/^max_time = .*/max_time = 12.0/' "$base" ;;
    tall) sed -e 's/^cylinder_height = 0.098 /cylinder_height = 0.180 /' \
              -e 's/^max_time = .*/max_time = 12.0/' "$base" ;;
    rim) sed -e 's/^count = 1400 /count = 822 /' -e 's/^max_time = .*/max_time = 12.0/' "$base" ;;
    *) echo "unknown rig $rig" >&2; exit 2 ;;
  esac | sed -e "s/^rest_kinetic_energy_per_seed = \(.*\)/rest_kinetic_energy_per_seed = \1\npile_hold_time = $hold/" \
             -e 's/^vtk_interval = \(.*\)/vtk_interval = \1\ndumps = true/' > "$cfg"
  grep -q '^dumps = true' "$cfg" && grep -q "^pile_hold_time = $hold" "$cfg" || { echo "$cfg: sed failed" >&2; exit 1; }
done
jobs_list=()
for s in $(seq 1 "$seeds"); do
  for rig in $rigs; do
    jobs_list+=("$rig$tag $s")
  done
done
printf '%s\n' "${jobs_list[@]}" | xargs -r -P "$jobs" -L 1 sh -c '
  out=$0; gpudem=$1; set_args=$2; rig=$3; s=$4; d="$out/$rig/seed_$s"
  [ -f "$d/result.json" ] && [ -f "$d/final.dump" ] && exit 0
  mkdir -p "$d"
  "$gpudem" run "$out/$rig.toml" --backend cpu --threads 1 --seed "$s" --out "$d" --json $set_args \
    > "$d/run.json" 2> "$d/run.log" || echo "$rig seed $s failed (see $d/run.log)" >&2
' "$out" "$gpudem" "$set_args"
