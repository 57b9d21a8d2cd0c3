#!/usr/bin/env bash
# One time-boxed call of the training pipeline (`pcfgrasp train pipeline`, pcfgrasp.training.pipeline) on
# a GPU machine: the paper-size networks by default (completion_paper, then paper_pcf, paper_pointnet,
# paper_on_completion), the data set regenerated there from the seed on every CPU. Run it again on the
# same machine to continue; every call exports the best networks so far.
#
# Run from the repository root, with .gpu/ from scripts/gpu_prepare.sh next to it (on the lent machines
# of this project: `run` with carry [".gpu"], command `bash scripts/gpu_train.sh`). Settings come from
# the environment:
#   MINUTES   budget of this call (default 8: the lent machines end a command at 10 minutes)
#   RUNS      run directories (default runs/gpu); DATA the data set (default data/grasp_v2)
#   EXPORT    weights folder for the exported networks (default $OUT/weights where OUT is set, else
#             $RUNS/weights); GraspPlanner.from_pretrained("paper_pcf", weights_dir=EXPORT) loads them
# Further arguments go to `pcfgrasp train pipeline` (e.g. --grasp paper_pcf --epochs 20).
set -euo pipefail
cd "$(dirname "$0")/.."
MINUTES="${MINUTES:-8}"
RUNS="${RUNS:-runs/gpu}"
DATA="${DATA:-data/grasp_v2}"
if [ -n "${OUT:-}" ]; then EXPORT="${EXPORT:-$OUT/weights}"; else EXPORT="${EXPORT:-$RUNS/weights}"; fi

if ! python3 -c "import trimesh, fpsample, rtree, embreex, fcl, fast_simplification" 2>/dev/null; then
    [ -d .gpu/whl ] || { echo "gpu_train: pcfgrasp's requirements are missing and there is no .gpu/whl (run scripts/gpu_prepare.sh)" >&2; exit 2; }
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/pcfgrasp-site \
        .gpu/whl/*.whl
    export PYTHONPATH="/tmp/pcfgrasp-site${PYTHONPATH:+:$PYTHONPATH}"
fi
if ! python3 -c "import pybullet_data" 2>/dev/null; then
    [ -d .gpu/pybullet_data ] || { echo "gpu_train: no pybullet here and no .gpu/pybullet_data (run scripts/gpu_prepare.sh)" >&2; exit 2; }
    export PCFGRASP_PYBULLET_DATA="$PWD/.gpu/pybullet_data"
fi
export PYTHONPATH="$PWD/src${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1
python3 -c "import torch; print('torch', torch.__version__, 'cuda', torch.cuda.is_available(), torch.cuda.get_device_name(0) if torch.cuda.is_available() else '')"

status=0
python3 -m pcfgrasp train pipeline --minutes "$MINUTES" --data "$DATA" --runs "$RUNS" --export-to "$EXPORT" \
    --no-progress "$@" || status=$?
if [ -n "${OUT:-}" ]; then
    cp "$RUNS/pipeline.json" "$OUT/" 2>/dev/null || true
    tail -n 40 "$RUNS/data_generate.log" > "$OUT/data_generate_tail.log" 2>/dev/null || true
fi
exit $status
