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
# The ideal world (today's debugging world: nominal truth, white noise) and what each part
# of the realistic world costs the refined stack on rotate-cw (that part held nominal).
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for s in circle-cw rotate-cw; do
  motion=$([ "$s" = rotate-cw ] && echo rotate || echo circle)
  printf 'name = "%s-ideal"\n[carrier]\nmotion = "%s"\n[world]\nmodel = "ideal"\n' "$s" "$motion" > "$tmp/$s-ideal.toml"
  ./target/release/irland sim --scenario "$tmp/$s-ideal.toml" --flights 200 --json "$out/$s-ideal.json" 2>/dev/null > "$out/$s-ideal.txt"
done
for part in start carrier mass attitude trim imu camera mount pixel latency sway reflections occlusion downwash ground_torque; do
  printf 'name = "rotate-cw-without-%s"\n[carrier]\nmotion = "rotate"\n[world.nominal]\n%s = true\n' "$part" "$part" > "$tmp/$part.toml"
  ./target/release/irland sim --scenario "$tmp/$part.toml" --flights 100 --json "$out/ablation-$part.json" 2>/dev/null > /dev/null
done
grep -h "success" "$out"/*.txt
