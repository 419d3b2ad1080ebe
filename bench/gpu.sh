#!/usr/bin/env bash
# The GPU benchmark (#26): policy step, end to end (both pools) and Eikonal at batch 256, 1,024
# and 4,096, and the 1,000-episode evaluation timed with its compilation, in one go; writes
# docs/results/bench-gpu.json (and the raw outputs beside it in docs/results/bench-gpu/).
#
# For a GPU machine without network where a CUDA build of jax is already installed (it may be
# newer than the pinned one). snmap's other dependencies come as wheels (bench/wheels.sh makes
# them on a machine with network): WHEELS=DIR bench/gpu.sh. With everything installed already,
# SNMAP_PY=/path/to/python bench/gpu.sh skips the install.
set -uo pipefail
cd "$(dirname "$0")/.."
# (OUT, BATCHES, EIK_BATCH, EVAL_EPISODES, EVAL_BATCH: smaller values for a dry run on a CPU)
out=${OUT:-docs/results/bench-gpu}
mkdir -p "$out"
py=${SNMAP_PY:-}
if [ -z "$py" ]; then
    # a venv that sees the system's CUDA jax; the rest from the wheels, never from the network
    python3 -m venv --system-site-packages .venv-gpu
    py=.venv-gpu/bin/python
    $py -m pip install -q --no-index --find-links "${WHEELS:-bench/wheels}" --no-deps \
        $(ls "${WHEELS:-bench/wheels}"/*.whl | grep -v -E '/(jax|jaxlib)-') || exit 1
    $py -m pip install -q --no-index --no-deps --no-build-isolation -e . || exit 1
fi
$py -c "import jax; print('jax', jax.__version__, jax.devices())" | tee "$out/devices.txt"
batches=${BATCHES:-256,1024,4096}
run() {  # name, command...: output in $out/NAME.txt, wall time in $out/NAME.time
    local name=$1; shift
    local t0=$(date +%s.%N)
    "$@" > "$out/$name.txt" 2>&1
    local rc=$?
    echo "$(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }') $rc" > "$out/$name.time"
    echo "$name: rc $rc, $(cut -d' ' -f1 "$out/$name.time") s"
}
run policy $py -m experiments.cli bench policy --batch "$batches" --json "$out/policy.json"
run end_to_end $py -m experiments.cli bench end_to_end --batch "$batches" --pool serial,lockstep --json "$out/end_to_end.json"
run eikonal $py -m experiments.cli bench eikonal --batch "${EIK_BATCH:-4096}" --json "$out/eikonal.json"
rm -rf /tmp/snmap-gpu-eval /tmp/snmap-gpu-eval-cache
# the evaluation from an empty compilation cache: compilation included in its time
run evaluate env SNMAP_CACHE_DIR=/tmp/snmap-gpu-eval-cache $py -m experiments.cli evaluate \
    --methods socialnav_map --episodes "${EVAL_EPISODES:-1000}" --batch "${EVAL_BATCH:-1024}" --pool lockstep --out /tmp/snmap-gpu-eval
$py - "$out" <<'PY'
import json, pathlib, sys
out = pathlib.Path(sys.argv[1])
doc = {"devices": (out / "devices.txt").read_text().strip()}
for name in ("policy", "end_to_end", "eikonal", "evaluate"):
    t, rc = (out / f"{name}.time").read_text().split()
    doc[name] = {"wall_s": round(float(t), 1), "rc": int(rc)}
    j = out / f"{name}.json"
    if j.exists():
        doc[name]["results"] = json.loads(j.read_text())
    if int(rc) != 0:
        doc[name]["tail"] = (out / f"{name}.txt").read_text()[-2000:]
r = pathlib.Path("/tmp/snmap-gpu-eval/results.json")
if r.exists():
    doc["evaluate"]["results"] = json.loads(r.read_text())["methods"]
dest = out.parent / (out.name + ".json")
dest.write_text(json.dumps(doc, indent=1) + "\n")
print("wrote", dest)
PY
