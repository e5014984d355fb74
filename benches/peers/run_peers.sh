#!/usr/bin/env bash
# Cross-code comparison (issue 14 item 8): the sphere version of the lifting-cylinder test in
# gpudem (the CPU reference) and in LIGGGHTS 3.8 (Debian's `liggghts` package), with the
# rolling torque's torsion part kept (EDEM's form, gpudem's default) and removed (LIGGGHTS's
# default), several seeds each. Both codes' piles are read by the same measurement
# (`gpudem measure-pile`: the config's views, fill height and bulk density definitions).
# Not part of CI: a run takes 1-4 minutes on one core.
#
# Usage: benches/peers/run_peers.sh OUT_DIR [N_SEEDS]   (default 3 seeds)
#        VARIANTS="on off epsd" benches/peers/run_peers.sh ...   (default "on off"; epsd:
#        the EPSD rolling law, torsion removed, against LIGGGHTS's epsd2)
#        python3 benches/peers/summarize.py OUT_DIR     (the table)
# Needs: target/release/gpudem (cargo build --release), liggghts, python3.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
out="${1:?usage: run_peers.sh OUT_DIR [N_SEEDS]}"
n="${2:-3}"
gpudem="$root/target/release/gpudem"
# LIGGGHTS wants a prime > 10000 as the insertion seed.
primes=(10007 10009 10037 10039 10061 10067 10069 10079 10091 10093)
# OpenMPI (under LIGGGHTS) refuses to run as root without these.
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
mkdir -p "$out"
for variant in ${VARIANTS:-on off}; do
    case "$variant" in
        on) cfg="$here/gpudem_spheres_250.toml"; torsion=on; rolling=cdt; tag="torsion_on" ;;
        off) cfg="$here/gpudem_spheres_250_no_torsion.toml"; torsion=off; rolling=cdt; tag="torsion_off" ;;
        epsd) cfg="$here/gpudem_spheres_250_epsd_no_torsion.toml"; torsion=off; rolling=epsd2; tag="epsd_torsion_off" ;;
        *) echo "unknown variant $variant (on, off, epsd)" >&2; exit 2 ;;
    esac
    for s in $(seq 1 "$n"); do
        g="$out/gpudem_${tag}_$s"
        "$gpudem" run "$cfg" --backend cpu --seed "$s" --out "$g" --json > "$g.json" || true
        l="$out/liggghts_${tag}_$s"
        mkdir -p "$l"
        python3 "$here/liggghts/make_tube_stl.py" > "$l/tube.stl"
        (cd "$l" && /usr/bin/time -f "%e" -o wall_s.txt liggghts \
            -in "$here/liggghts/in.repose_spheres" -var seed "${primes[$((s - 1))]}" \
            -var torsion "$torsion" -var rolling "$rolling" -var out . > screen.txt 2>&1)
        for d in fill final; do
            "$gpudem" measure-pile "$l/$d.dump" --config "$cfg" --json > "$l/$d.json"
        done
    done
done
