"""What a CUDA machine does with the paper preset's shapes, on synthetic inputs (no simulator, no open3d, no data):

    .venv/bin/python tools/gpu_check.py [--device cuda] [--iterations 40]           # one process
    torchrun --standalone --nproc_per_node N tools/gpu_check.py --ddp-only          # training on N GPUs

Needs torch, numpy and this repository only. Prints, one line each: training iterations/s of the real training loop
(mindmap.stages.train.train, batch 32) in fp32 and bf16; policy decisions/s (100 DDPM steps) at batch 1 and 16;
images/s of the DINOv2 ViT-S/14 architecture at 448 px (random weights: timing only); and that a checkpoint saved
on the device loads and samples on the CPU with the same result. Shapes: 32 x 32 RGB-D tokens and 2048 map tokens
of 384 channels (DINOv2 without PCA), embedding 120, 8 heads (mindmap.variants, preset paper).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run as a file, from any directory

from mindmap.data.sample import PolicyShape  # noqa: E402
from mindmap.distributed import current_world  # noqa: E402
from mindmap.features.dinov2 import ViTS14  # noqa: E402
from mindmap.policy.checkpoint import build_policy, load_policy  # noqa: E402
from mindmap.stages.train import train  # noqa: E402
from mindmap.variants import build_config  # noqa: E402

WORKSPACE = (-0.45, -0.45, 0.78, 0.45, 0.45, 1.30)
RGBD_TOKENS, FEATURES = 32 * 32, 384


class SyntheticSamples:
    """Random samples in the mindmap/data/sample.py schema at the paper preset's token counts (made on first use,
    so a step costs what a cached dataset's step does: collate and copy, not generation)."""

    def __init__(self, count: int, mesh_tokens: int, history: int, seed: int = 0):
        g = torch.Generator().manual_seed(seed)
        low, high = torch.tensor(WORKSPACE[:3]), torch.tensor(WORKSPACE[3:])

        def points(*shape):
            return low + torch.rand(*shape, 3, generator=g) * (high - low)

        def rot6d(*shape):
            return torch.nn.functional.normalize(torch.randn(*shape, 2, 3, generator=g), dim=-1).flatten(-2)

        self.samples = [dict(rgbd_xyz=points(RGBD_TOKENS), rgbd_feat=torch.randn(RGBD_TOKENS, FEATURES, generator=g),
                             rgbd_mask=torch.ones(RGBD_TOKENS, dtype=torch.bool), mesh_xyz=points(mesh_tokens),
                             mesh_feat=torch.randn(mesh_tokens, FEATURES, generator=g),
                             mesh_mask=torch.ones(mesh_tokens, dtype=torch.bool), history_pos=points(history, 1),
                             history_rot6d=rot6d(history, 1), history_closedness=torch.zeros(history, 1),
                             history_head_yaw=torch.zeros(history), target_pos=points(1), target_rot6d=rot6d(1),
                             target_closedness=torch.ones(1), target_head_yaw=torch.zeros(()))
                        for _ in range(count)]

    def __len__(self):
        return len(self.samples)

    def __getitem__(self, index):
        return self.samples[index]


def paper_config(device: str, precision: str, iterations: int, batch_size: int = 32):
    return build_config("mug_in_drawer", "mindmap", 0, "paper", [
        f"train.iterations={iterations}", f"train.val_every={iterations}", f"train.batch_size={batch_size}",
        f"runtime.device={device}", f"runtime.precision={precision}"])


def train_rate(device: str, precision: str, iterations: int, data: SyntheticSamples, out: Path,
               batch_size: int) -> dict:
    """Iterations/s of train() on `data` (the last step writes the checkpoints: included)."""
    cfg = paper_config(device, precision, iterations, batch_size)
    shape = PolicyShape(FEATURES, 1, False, WORKSPACE)
    train(cfg, data, None, out / f"warm-{precision}", shape, progress=False)  # kernels, allocator, autotune
    summary = train(cfg, data, None, out / precision, shape, progress=False)
    return dict(it_per_s=summary["it_per_s"], device=summary["device"], world_size=summary["world_size"])


def decision_rate(policy, data: SyntheticSamples, batch_size: int, device: torch.device, repeats: int,
                  steps: int) -> float:
    batch = torch.utils.data.default_collate([data[i % len(data)] for i in range(batch_size)])
    batch = {k: v.to(device) for k, v in batch.items()}
    generators = [torch.Generator().manual_seed(i) for i in range(batch_size)]
    policy.sample(batch, generators, steps=steps)
    synchronize(device)
    start = time.perf_counter()
    for _ in range(repeats):
        policy.sample(batch, generators, steps=steps)
    synchronize(device)
    return batch_size * repeats / (time.perf_counter() - start)


def vit_rate(device: torch.device, precision: str, batch_size: int, repeats: int = 5) -> float:
    model = ViTS14().eval().to(device)
    x = torch.randn(batch_size, 3, 448, 448, device=device)
    dtype = torch.bfloat16 if precision == "bf16" else None
    with torch.inference_mode(), torch.autocast(device.type, dtype=dtype, enabled=dtype is not None):
        model(x)
        synchronize(device)
        start = time.perf_counter()
        for _ in range(repeats):
            model(x)
        synchronize(device)
    return batch_size * repeats / (time.perf_counter() - start)


def synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def checkpoint_on_cpu(trained: Path, data: SyntheticSamples, device: torch.device) -> float:
    """Max |difference| of a decision sampled by the device's policy and by its checkpoint loaded on the CPU."""
    cpu_policy, _ = load_policy(trained)
    device_policy = build_policy(paper_config("cpu", "fp32", 1), PolicyShape(FEATURES, 1, False, WORKSPACE))
    device_policy.load_state_dict(cpu_policy.state_dict())
    device_policy = device_policy.to(device).eval()
    batch = torch.utils.data.default_collate([data[0]])
    on_cpu = cpu_policy.sample(batch, torch.Generator().manual_seed(0), steps=10)["pos"]
    on_device = device_policy.sample({k: v.to(device) for k, v in batch.items()}, torch.Generator().manual_seed(0),
                                     steps=10)["pos"].cpu()
    return float((on_cpu - on_device).abs().max())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--iterations", type=int, default=40)
    parser.add_argument("--ddp-only", action="store_true", help="only the training rate (under torchrun)")
    parser.add_argument("--quick", action="store_true", help="batch 2, 2 denoising steps, 2 ViT images: checks this "
                                                             "script on a CPU in minutes, its figures mean nothing")
    args = parser.parse_args(argv)
    world = current_world()
    cfg = paper_config(args.device, "fp32", 1)
    data = SyntheticSamples(64, cfg.reconstruction.num_vertices, cfg.model.history)
    report = {}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        for precision in (("fp32",) if args.ddp_only else ("fp32", "bf16")):
            report[f"train_{precision}"] = train_rate(args.device, precision, args.iterations, data, out,
                                                      2 if args.quick else 32)
        if args.ddp_only:
            if world.is_main:
                print(json.dumps(report))
            return 0
        device = torch.device(report["train_fp32"]["device"].split(" ")[0])
        steps, images = (2, 2) if args.quick else (100, 16)
        policy, _ = load_policy(out / "fp32")
        policy = policy.to(device)
        name = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
        report.update(device=name, torch=torch.__version__,
                      decisions_per_s_batch1=decision_rate(policy, data, 1, device, 3, steps),
                      decisions_per_s_batch16=decision_rate(policy, data, 16, device, 2, steps),
                      vit448_images_per_s_fp32=vit_rate(device, "fp32", images),
                      vit448_images_per_s_bf16=vit_rate(device, "bf16", images),
                      checkpoint_cpu_max_abs_diff=checkpoint_on_cpu(out / "fp32", data, device))
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
