#!/usr/bin/env bash
# Dev-only: 1- vs 2-thread wall time of stairs_dataset on pipelines/examples/stairs_speed.toml,
# alternating, then one 2-thread process against two 1-thread processes at the same moment
# (what the machine's cores give to independent work). Each run uses its own scratch workspace.
# Usage: tools/thread_scaling.sh [pairs]   (needs a built `cargo build --release`)
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
bin="${CARGO_TARGET_DIR:-$root/target}/release/pipeline"
spec="$root/pipelines/examples/stairs_speed.toml"
pairs="${1:-3}"
ws1=$(mktemp -d) ws2=$(mktemp -d)
trap 'rm -rf "$ws1" "$ws2"' EXIT
wall() { (cd "$1" && "$bin" run stairs_speed -p "$spec" --force --threads "$2" --json 2>/dev/null) |
  python3 -c "import sys,json; print(round([json.loads(l) for l in sys.stdin if '\"stage\"' in l][0]['metrics']['wall_seconds'],2))"; }
for rep in $(seq "$pairs"); do
  t1=$(wall "$ws1" 1); t2=$(wall "$ws1" 2)
  echo "pair $rep: 1 thread $t1 s, 2 threads $t2 s, speed-up $(python3 -c "print(round($t1/$t2,2))")"
done
wall "$ws1" 1 > "$ws1/a" & wall "$ws2" 1 > "$ws2/b" & wait
echo "two 1-thread processes at once: $(cat "$ws1/a") s and $(cat "$ws2/b") s (each 1200 episodes)"
