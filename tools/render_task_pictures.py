"""Save an ego-view and an external-view picture per task: docs/images/<task>_ego.png, <task>_external.png.

    python tools/render_task_pictures.py [--tasks cube_stacking,mug_in_drawer] [--size 256] [--seed 0]

The expert runs until its first keypose is reached (the look pose for the arm tasks: the ego camera
then shows the memory cue), then both cameras are rendered.
"""
from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path


def render_pictures(task: str, size: int = 256, seed: int = 0, out_dir: str | Path = "docs/images",
                    keyposes: int = 1) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.image as mpimg

    from mindmap.tasks import get_task, task_config
    from mindmap.tasks.executor import execute_keypose

    spec = get_task(task)
    cfg = replace(task_config(task), image_size=size)
    env = spec.make_env(cfg)
    try:
        env.reset(seed)
        expert = spec.make_expert(env)
        for _ in range(keyposes):
            kp = expert.next_keypose()
            if kp is None:
                break
            execute_keypose(env, kp, cfg.keypose_timeout)
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = [out / f"{task}_ego.png", out / f"{task}_external.png"]
        mpimg.imsave(paths[0], env.render_ego().rgb)
        mpimg.imsave(paths[1], env.render_external().rgb)
        return paths
    finally:
        env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default="cube_stacking,mug_in_drawer")
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--keyposes", type=int, default=1, help="expert keyposes to execute before rendering")
    parser.add_argument("--out", default="docs/images")
    args = parser.parse_args()
    for task in args.tasks.split(","):
        for path in render_pictures(task, args.size, args.seed, args.out, args.keyposes):
            print(path)


if __name__ == "__main__":
    main()
