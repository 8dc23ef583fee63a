#!/usr/bin/env bash
# The A/B table of issue 12 (docs/benchmarks.md, "The architecture, side by side"):
# each case timed in turns at 30e9b56 (before) and at the working tree (after).
#   bash benchmarks/ab_issue12.sh [ROUNDS]   -> benchmarks/results/ab_issue12.md
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-3}
out=benchmarks/results/ab_issue12.md
mkdir -p benchmarks/results
{
  echo "# Issue 12 A/B: 30e9b56 against the working tree ($(git rev-parse --short HEAD)), $rounds rounds"
  for spec in "fig14" "fig16" "fig29" "fig37" "cornell --set aa=jittered:16:all"; do
    echo
    echo "## $spec (500 x 500)"
    # shellcheck disable=SC2086
    python benchmarks/ab.py --base 30e9b56 --rounds "$rounds" --preset $spec --width 500 --height 500
  done
} | tee "$out"
