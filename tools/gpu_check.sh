#!/usr/bin/env bash
# The GPU figures of the README, in one command under 8 minutes, on synthetic inputs of the paper preset's shapes:
# needs a CUDA torch, numpy, tqdm and threadpoolctl (no simulator, open3d or data):
#     bash tools/gpu_check.sh            # DEVICE=cpu bash tools/gpu_check.sh checks the script itself on a CPU
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-$( [ -x .venv/bin/python ] && echo .venv/bin/python || echo python3 )}
DEVICE=${DEVICE:-cuda}
ITERATIONS=${ITERATIONS:-40}
export PYTHONUNBUFFERED=1 OMP_NUM_THREADS=${OMP_NUM_THREADS:-4}
if [ "$DEVICE" = cuda ]; then
    GPUS=$("$PY" -c "import torch; print(torch.cuda.device_count())")
    [ "$GPUS" -ge 1 ] || { echo "error: this torch sees no CUDA device; DEVICE=cpu checks the script" >&2; exit 2; }
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
    QUICK=""
else
    GPUS=2 QUICK=--quick  # two gloo processes: the torchrun path on a CPU, figures that only check the script
fi
echo "== one process on $DEVICE: training (fp32, bf16), decisions, ViT-S/14 at 448 px, checkpoint on CPU"
timeout 300 "$PY" tools/gpu_check.py --device "$DEVICE" --iterations "$ITERATIONS" $QUICK
echo "== torchrun, $GPUS processes: training at the same global batch"
timeout 150 "$PY" -m torch.distributed.run --standalone --nproc_per_node "$GPUS" tools/gpu_check.py \
    --device "$DEVICE" --iterations "$ITERATIONS" --ddp-only $QUICK
