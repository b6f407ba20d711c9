"""Does evaluation see, after reset(seed), exactly the frames the demo recorded at frame 0 (ego and external)?

    .venv/bin/python experiments/studies/privileged_check/reset_frame_parity.py runs/demos/<dir> [N]

Prints, per demo and camera, the largest difference in RGB, depth (m), camera-to-world pose, intrinsics and
the number of robot-mask pixels that differ; all zero means the two code paths render the same scene.
"""
import sys

import numpy as np

from mindmap.config_io import load_config
from mindmap.data.demo_file import list_episodes, read_episode
from mindmap.tasks import get_task


def main() -> None:
    demos = sys.argv[1]
    count = int(sys.argv[2]) if len(sys.argv) > 2 else 2
    cfg = load_config(demos)  # the demos' own config.json: the task the frames were recorded in
    spec = get_task(cfg.task.name)
    env = spec.make_env(cfg.task)
    for path in list_episodes(demos)[:count]:
        ep = read_episode(path)
        env.reset(ep.seed)
        for name, live, recorded in (("external", env.render_external(), ep.external), ("ego", env.render_ego(), ep.ego)):
            print(f"seed {ep.seed} {name}: rgb {int(np.abs(live.rgb.astype(int) - recorded.rgb[0].astype(int)).max())}, "
                  f"depth {float(np.nanmax(np.abs(live.depth - recorded.depth[0]))):.2g}, "
                  f"pose {float(np.abs(live.cam_to_world - recorded.cam_to_world[0]).max()):.2g}, "
                  f"intrinsics {float(np.abs(live.intrinsics - recorded.intrinsics[0]).max()):.2g}, "
                  f"mask pixels {int((live.robot_mask != recorded.robot_mask[0]).sum())}")
    env.close()


if __name__ == "__main__":
    main()
