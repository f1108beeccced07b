#!/usr/bin/env bash
# Regenerates docs/results/: 200 flights per built-in scenario with the refined stack and
# in paper mode, 100 per hard scenario. Deterministic apart from the wall-clock line.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
out=docs/results
mkdir -p "$out"
for s in circle-cw circle-ccw rotate-cw rotate-ccw; do
  ./target/release/irland sim --scenario "$s" --flights 200 --json "$out/$s.json" 2>/dev/null > "$out/$s.txt"
  ./target/release/irland sim --scenario "$s" --flights 200 --estimator paper --json "$out/$s-paper.json" 2>/dev/null > "$out/$s-paper.txt"
done
for f in config/scenarios/*.toml; do
  n=$(basename "$f" .toml)
  ./target/release/irland sim --scenario "$f" --flights 100 --json "$out/$n.json" 2>/dev/null > "$out/$n.txt"
done
grep -h "success" "$out"/*.txt
