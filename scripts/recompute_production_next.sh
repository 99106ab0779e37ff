#!/bin/sh
# Recompute the SC and BCC cases of the three datasets at the `production` mesh setting (named
# `production-next` while this ran; the former `production` is `production-v2`)
# (FCC is meshed as at `production-v2`: its records stand). Resumable: every sweep skips the
# cases already recorded, so rerun this script until `--status` reports all of them done
# (a failed case stays failed on a rerun: pass --retry-failed to solve it again).
#   scripts/recompute_production_next.sh                  # solve (2 workers; WORKERS=1 for one)
#   scripts/recompute_production_next.sh --status         # progress only, solves nothing
#   scripts/recompute_production_next.sh --retry-failed   # also the cases that failed
# Exit 1 (some case failed, or --status: not complete) goes on to the next set; any other
# code (stopped by a signal, another sweep holds the folder, bad input) stops the script.
# Order: BCC first (fast), then the SC grid (shuffled, so that a partial sweep covers the whole
# range; x <-> z images reflected), then the SC hold-out and selection cases. Seeds as for
# the v2 sets (data/README.md):
# `--random 300 --packing all --seed 1` drew SC with seed 1 and BCC with seed 2, the selection
# set (seed 11) SC 11 and BCC 12.
cd "$(dirname "$0")/.." || exit 2
extra="$*"
# MUMPS block low-rank factors at tolerance 1e-9 (since 2026-12-21, from the 65th BCC hold-out case on):
# ~30 % less solve time on a 570k-unknown SC cell, drags within ~1e-9 of full rank; each
# record's solver description ("blr 1e-09") and residual say which was used
# (the caller's PETSC_OPTIONS come last, so they win)
export PETSC_OPTIONS="-dragnet_direct_mat_mumps_icntl_35 2 -dragnet_direct_mat_mumps_cntl_7 1e-9 ${PETSC_OPTIONS:-}"
# records written while `production-next` named these settings: relabel them first, or the
# sweeps refuse a folder whose records name another resolution (does nothing once done)
v3=$(ls -d data/sweeps/table51-v3 data/sweeps/random_holdout-v3 data/sweeps/random_select-v3 2>/dev/null)
# shellcheck disable=SC2086
if [ -n "$v3" ]; then .venv/bin/python scripts/relabel_resolutions.py $v3 > /dev/null || exit 2; fi
G=".venv/bin/dragnet generate --clearance 2e-5 --resolution production --workers ${WORKERS:-2}"
# shellcheck disable=SC2086
rc=0
run() {
    $G "$@" $extra
    code=$?
    if [ "$code" -eq 1 ]; then rc=1; elif [ "$code" -ne 0 ]; then exit "$code"; fi
}
run --grid BCC --shuffle --seed 0 --out data/sweeps/table51-v3 --symmetry
run --random 100 --packing BCC --seed 2 --out data/sweeps/random_holdout-v3
run --random 50 --packing BCC --seed 12 --out data/sweeps/random_select-v3
# SC grid with --reflect (2026-12-21, after 160 solved cases): one cell of each orbit under
# the x <-> z swap and the flow-reversed mirror image in y = L/2 is solved, the others are
# written as its images (reflected_from, reflection; data/README.md): 772 solves for 2042
run --grid SC --shuffle --seed 0 --out data/sweeps/table51-v3 --symmetry --reflect
run --random 100 --packing SC --seed 1 --out data/sweeps/random_holdout-v3
run --random 50 --packing SC --seed 11 --out data/sweeps/random_select-v3
exit $rc
