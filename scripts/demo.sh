#!/usr/bin/env bash
# mavilc demo: the plant and the ground station as two processes over MAVLink (UDP loopback),
# take-off learned for 9 iterations with SPD, in lockstep. Prints the table, the speed
# (simulated time / wall time) and where the plots and the report are.
#
#   scripts/demo.sh [extra ilc-gcs fly options, e.g. --mission xy]
#
# Environment: PORT (default 14550), OUT (default out/demo), VENV (default .venv).
set -euo pipefail
cd "$(dirname "$0")/.."
PORT="${PORT:-14550}"
OUT="${OUT:-out/demo}"
VENV="$(realpath -m "${VENV:-.venv}")"

if [ ! -x "$VENV/bin/python" ]; then
    echo "demo: creating $VENV and installing mavilc"
    python3 -m venv "$VENV"
    "$VENV/bin/python" -m pip install --quiet --upgrade pip
fi
# Is mavilc installed in the venv? Ask from outside the repository: from its root, the current
# directory is on sys.path and "import ilc_gcs" succeeds without any install (then numpy fails).
if ! (cd / && "$VENV/bin/python" -c "import importlib.metadata as m; m.distribution('mavilc')
import ilc_gcs, sitl_plant, protocol, numpy, numba, pymavlink, zenoh") 2>/dev/null; then
    echo "demo: installing mavilc into $VENV (pip install -e .)"
    "$VENV/bin/python" -m pip install --quiet -e .
fi
PY="$VENV/bin/python"
mkdir -p "$OUT"

"$PY" -m sitl_plant --out "udpout:127.0.0.1:$PORT" --clock lockstep --disturbance repetitive \
    --max-wall-s 600 >"$OUT/plant.log" 2>&1 &
PLANT_PID=$!
cleanup() { kill "$PLANT_PID" 2>/dev/null || true; wait "$PLANT_PID" 2>/dev/null || true; }
trap cleanup EXIT INT TERM
# The plant compiles its numba kernels before its first heartbeat (a minute on a busy machine with a
# cold cache, a second once cached): wait for its "kernels ready" line, bounded, before flying.
echo "demo: starting sitl-plant (first run on this machine: compiling its numba kernels)"
for _ in $(seq 1 300); do
    grep -q "numba kernels ready" "$OUT/plant.log" 2>/dev/null && break
    kill -0 "$PLANT_PID" 2>/dev/null || { echo "demo: sitl-plant exited:"; cat "$OUT/plant.log"; exit 1; }
    sleep 1
done
grep "numba kernels ready" "$OUT/plant.log" || { echo "demo: sitl-plant not ready after 300 s:"; cat "$OUT/plant.log"; exit 1; }

"$PY" -m ilc_gcs.cli fly --connect "udpin:127.0.0.1:$PORT" --mission takeoff --law spd --iterations 9 \
    --store-root "$OUT/store" --fresh \
    --json "$OUT/report.json" --plots "$OUT" "$@"
echo "demo: plots in $OUT/ (convergence.png, tracking.png), report $OUT/report.json, plant log $OUT/plant.log"
