#!/bin/sh
# After scripts/finish_recompute.py: retrain the shipped model on the new data/*.csv and rerun
# the benchmarks whose results the README and data/README.md quote, each into its file under
# benchmarks/results/ (a header line with the command, date and machine; written to a .tmp
# file first, so that a failed step leaves the former results in place). About 15 minutes on
# this 2-core VM; run it on an otherwise idle machine, then review the diffs (notes added by
# hand to the former files are in git) and copy the figures into the READMEs:
#   scripts/finish_benchmarks.sh            # all steps
#   scripts/finish_benchmarks.sh train      # one step: stats train results compare swap leakage figures
cd "$(dirname "$0")/.." || exit 2
export OMP_NUM_THREADS=1
R=benchmarks/results
PY=.venv/bin/python
steps="${*:-stats train results compare swap leakage figures}"

stamp() {
    # shellcheck disable=SC1091
    os=$(. /etc/os-release && echo "$PRETTY_NAME")
    echo "# OMP_NUM_THREADS=1 $*"
    echo "# $(date -u '+%Y-%m-%d %H:%M') UTC, $os, $(nproc --all) cores, load average $(cut -d' ' -f1-3 /proc/loadavg) at the start; data/*.csv at $(git rev-parse --short HEAD)"
}

run() {
    out=$1
    shift
    echo "== $out: $*" >&2
    if { stamp "$@" && "$@"; } > "$out.tmp" 2>&1; then
        mv "$out.tmp" "$out"
    else
        echo "failed: $* (output in $out.tmp)" >&2
        exit 1
    fi
}

for step in $steps; do
    case $step in
    train)
        # shellcheck disable=SC2046
        run $R/train_default.txt $PY benchmarks/train_default.py --seeds $(seq 0 29) \
            --select-on data/random_select.csv
        ;;
    stats) run $R/dataset_stats.txt $PY benchmarks/dataset_stats.py ;;
    results) run $R/results_table.md $PY benchmarks/results_table.py ;;
    compare) run $R/compare_resolutions.txt $PY benchmarks/compare_resolutions.py ;;
    swap)
        for t in xz y xz+y; do
            run "$R/swap_pairs_$t.txt" $PY benchmarks/swap_pairs.py --transform "$t"
        done
        cat "$R/swap_pairs_xz.txt" "$R/swap_pairs_y.txt" "$R/swap_pairs_xz+y.txt" > $R/swap_pairs.txt
        rm -f "$R/swap_pairs_xz.txt" "$R/swap_pairs_y.txt" "$R/swap_pairs_xz+y.txt"
        ;;
    leakage) run $R/split_leakage.txt $PY benchmarks/split_leakage.py ;;
    figures)
        # the notebooks write docs/figures/*.png from the committed data and model
        for nb in notebooks/0*.py; do
            echo "== $nb" >&2
            (cd notebooks && MPLBACKEND=Agg ../$PY "$(basename "$nb")" > /dev/null) || exit 1
        done
        ;;
    *)
        echo "unknown step $step (stats train results compare swap leakage figures)" >&2
        exit 2
        ;;
    esac
done
