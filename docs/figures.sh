#!/usr/bin/env bash
# Regenerates the figures of the front page and the guide (issue 35): the main job on the
# embedded default (`sinfonia run`: the paper's injection, full span, its landscape and the
# posterior of the noisy injection) and a model comparison of the paper's noisy injection
# (`sinfonia compare`), then copies the PNGs the pages embed into OUT (default docs/img).
# About 1.5 min on 2 cores after the build. `.ci/run` runs it into a temporary folder, so CI
# runs the README's main job and checks that every embedded figure is still made.
# SINFONIA_BIN=PATH uses a given binary instead of `cargo build --release`.
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-docs/img}"
bin="${SINFONIA_BIN:-}"
if [ -z "$bin" ]; then
    cargo build --release --quiet
    bin=target/release/sinfonia
fi
work=$(mktemp -d "${TMPDIR:-/tmp}/sinfonia-figures.XXXXXX")
trap 'rm -rf "$work"' EXIT
echo "figures: sinfonia run --out $work/run (the main job)" >&2
"$bin" run --out "$work/run" > "$work/run.txt"
echo "figures: sinfonia compare fits/paper-drag-posterior.toml --out $work/compare" >&2
"$bin" compare fits/paper-drag-posterior.toml --out "$work/compare" > "$work/compare.txt"
mkdir -p "$out"
# source in the job's output -> the name the pages embed
while read -r from to; do
    [ -s "$work/$from" ] || { echo "figures: ERROR: $from was not written" >&2; exit 1; }
    cp "$work/$from" "$out/$to"
    echo "figures: $out/$to" >&2
done <<LIST
run/paper-drag-posterior-corner.png corner.png
run/paper-drag-landscape.png landscape.png
run/paper-drag-dephasing.png dephasing.png
run/paper-drag-residual.png residual.png
run/paper-drag-posterior-tempering.png tempering.png
compare/paper-drag-posterior-compare-residuals.png compare-residuals.png
LIST
# every figure a page embeds is one this script makes
missing=0
for f in $(grep -ho 'docs/img/[A-Za-z0-9_.-]*\.png\|img/[A-Za-z0-9_.-]*\.png' README.md docs/*.md | sed 's#^docs/##; s#^img/##' | sort -u); do
    [ -s "$out/$f" ] || { echo "figures: ERROR: a page embeds img/$f, which this script does not make" >&2; missing=1; }
done
[ "$missing" -eq 0 ]
echo "figures: done" >&2
