#!/usr/bin/env bash
# Throughput sweep of LAMMPS gran/hooke/history on the grainflow benchmark case.
# Usage (from the repository root):  bash benchmarks/lammps/bench_sweep.sh
# Cases (data files up to ~200 MB) go to $WORKDIR, outside the repository.
# Thermo every 200 steps so a common window (steps 0-400) exists for all N.
# Every (N, phi, ranks) configuration runs twice (interleaved ranks 1, 2, 1, 2).
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
WORKDIR="${WORKDIR:-/tmp/grainflow_lammps}"
OUT="${OUT:-$HERE/results_lammps.json}"
REPEAT="${REPEAT:-2}"
run() { python3 "$HERE/run_lammps.py" --workdir "$WORKDIR" --ranks 1 2 --repeat "$REPEAT" \
          --seed 0 --thermo 200 --json "$OUT" "$@"; }
for phi in 0.1 0.3; do
  run --n 10000   --phi "$phi" --steps 60000
  run --n 100000  --phi "$phi" --steps 5000
done
if [[ "${SKIP_1E6:-0}" != 1 ]]; then
  run --n 1000000 --phi 0.3 --steps 400
fi
