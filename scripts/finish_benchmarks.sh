#!/bin/sh
# After scripts/finish_recompute.py (and a commit of its data/): retrain the shipped model on
# the new data/*.csv and rerun the benchmarks whose results the README and data/README.md
# quote, each into its file under benchmarks/results/ (header lines with the command, date,
# machine and commit; written to a .tmp file first, so that a failed step leaves the former
# results in place). About 25 minutes on this 2-core VM; run it on an otherwise idle machine,
# then review the diffs (notes added by hand to the former files are in git) and copy the
# figures into the READMEs:
#   scripts/finish_benchmarks.sh                # all steps
#   scripts/finish_benchmarks.sh train faxen    # some: stats train faxen results compare swap leakage figures
cd "$(dirname "$0")/.." || exit 2
export OMP_NUM_THREADS=1
R=benchmarks/results
PY=.venv/bin/python
ALL="stats train faxen results compare swap leakage figures"
steps="${*:-$ALL}"

if [ -n "$(git status --porcelain data)" ]; then
    echo "data/ has uncommitted changes: commit them first (the results name the commit)" >&2
    exit 2
fi

# the per-transform parts of the swap step never outlive the script
trap 'rm -f "$R/swap_pairs_xz.txt" "$R/swap_pairs_y.txt" "$R/swap_pairs_xz+y.txt"' EXIT

stamp() {
    # $1: comment marker ("#", or "<!--" for Markdown); the rest: the command
    c=$1
    shift
    end=""
    [ "$c" = "<!--" ] && end=" -->"
    # shellcheck disable=SC1091
    os=$(. /etc/os-release && echo "$PRETTY_NAME")
    echo "$c OMP_NUM_THREADS=1 $*$end"
    echo "$c $(date -u '+%Y-%m-%d %H:%M') UTC, $os, $(nproc --all) cores, load average $(cut -d' ' -f1-3 /proc/loadavg) at the start; data/*.csv of commit $(git rev-parse --short HEAD)$end"
}

run() {
    # run OUT CMD...: CMD's output (after the stamp) into OUT, through OUT.tmp
    out=$1
    shift
    c="#"
    case $out in *.md) c="<!--" ;; esac
    echo "== $out: $*" >&2
    if { stamp "$c" "$@" && "$@"; } > "$out.tmp" 2>&1; then
        mv "$out.tmp" "$out"
    else
        echo "failed: $* (output in $out.tmp)" >&2
        exit 1
    fi
}

for step in $steps; do
    case $step in
    stats) run $R/dataset_stats.txt $PY benchmarks/dataset_stats.py ;;
    train)
        # shellcheck disable=SC2046
        run $R/train_default.txt $PY benchmarks/train_default.py --seeds $(seq 0 29) \
            --select-on data/random_select.csv
        ;;
    faxen)
        # the 8-input comparison of the README ("Faxén (beyond the study)"): not the shipped model
        tmp=$(mktemp -d)
        # shellcheck disable=SC2046
        run $R/train_faxen_input.txt $PY benchmarks/train_default.py --extra-input faxen \
            --seeds $(seq 0 29) --select-on data/random_select.csv --out "$tmp/faxen.npz"
        run $R/train_faxen_input_table.md $PY benchmarks/results_table.py --model "$tmp/faxen.npz"
        rm -rf "$tmp"
        ;;
    results) run $R/results_table.md $PY benchmarks/results_table.py ;;
    compare) run $R/compare_resolutions.txt $PY benchmarks/compare_resolutions.py ;;
    swap)
        for t in xz y xz+y; do
            run "$R/swap_pairs_$t.txt" $PY benchmarks/swap_pairs.py --transform "$t"
        done
        cat "$R/swap_pairs_xz.txt" "$R/swap_pairs_y.txt" "$R/swap_pairs_xz+y.txt" > "$R/swap_pairs.txt.tmp" &&
            mv "$R/swap_pairs.txt.tmp" "$R/swap_pairs.txt"
        rm -f "$R/swap_pairs_xz.txt" "$R/swap_pairs_y.txt" "$R/swap_pairs_xz+y.txt"
        ;;
    leakage) run $R/split_leakage.txt $PY benchmarks/split_leakage.py ;;
    figures)
        # the notebooks as tests/test_notebooks.py runs them, writing docs/figures/*.png in
        # place (git has the former ones); their printed output, which the README quotes,
        # into benchmarks/results/notebooks.txt
        : > "$R/notebooks.txt.tmp"
        for nb in notebooks/[0-9][0-9]_*.py; do
            echo "== $nb" | tee -a "$R/notebooks.txt.tmp" >&2
            (cd notebooks && DRAGNET_FIGURES="$PWD/../docs/figures" MPLBACKEND=Agg \
                ../$PY "$(basename "$nb")") >> "$R/notebooks.txt.tmp" 2>&1 ||
                { echo "failed: $nb (output in $R/notebooks.txt.tmp)" >&2; exit 1; }
        done
        mv "$R/notebooks.txt.tmp" "$R/notebooks.txt"
        ;;
    *)
        echo "unknown step $step ($ALL)" >&2
        exit 2
        ;;
    esac
done
