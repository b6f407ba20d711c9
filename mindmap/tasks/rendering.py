"""Offscreen MuJoCo rendering of a task's cameras into api.CameraFrame (upright images, metric depth, masks)."""
from __future__ import annotations

import numpy as np

from mindmap.tasks.api import CameraFrame

GL_STATE = {"created": False}  # whether this process made a GL context yet (numba must be warm before one exists)


def apply_render_flags(sim) -> None:
    """Shadows and reflections off (2x cheaper on llvmpipe), collision geoms (group 0) hidden, visual
    geoms (groups 1, 2) shown; call after every (re)created context."""
    import mujoco
    ctx = sim._render_context_offscreen
    ctx.vopt.geomgroup[0], ctx.vopt.geomgroup[1], ctx.vopt.geomgroup[2] = 0, 1, 1
    ctx.vopt.geomgroup[3] = 0
    scn = ctx.scn
    scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
    scn.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0  # a large textured box; the sky renders black instead


def ensure_render_context(sim) -> None:
    """Create the offscreen context if missing (first use, after a hard reset) and apply the flags."""
    if sim._render_context_offscreen is None:
        from robosuite.utils.binding_utils import MjRenderContextOffscreen
        # no multisampling: 4x fewer fragments on llvmpipe, and edge pixels keep one exact depth/segment id
        sim.model._model.vis.quality.offsamples = 0
        MjRenderContextOffscreen(sim, device_id=-1)  # registers itself with sim
        GL_STATE["created"] = True
    apply_render_flags(sim)


def render_camera(sim, camera: str, size: int, robot_geoms: np.ndarray, cue_geoms: np.ndarray) -> CameraFrame:
    """Render `camera` at size x size into a CameraFrame (flipped upright, metric depth, OpenCV pose).

    robot_geoms / cue_geoms: bool lookup arrays over geom ids (True = that geom belongs to the robot / cue).
    """
    import mujoco
    from robosuite.utils import camera_utils as cu
    ensure_render_context(sim)
    rgb, depth = sim.render(width=size, height=size, camera_name=camera, depth=True)
    seg = sim.render(width=size, height=size, camera_name=camera, segmentation=True)
    rgb, depth, seg = rgb[::-1], depth[::-1], seg[::-1]  # OpenGL row 0 is the bottom
    depth = cu.get_real_depth_map(sim, depth).astype(np.float32)
    is_geom = seg[..., 0] == int(mujoco.mjtObj.mjOBJ_GEOM)
    ids = np.where(is_geom, seg[..., 1], -1)
    robot_mask = np.where(ids >= 0, robot_geoms[np.clip(ids, 0, None)], False)
    cue_mask = np.where(ids >= 0, cue_geoms[np.clip(ids, 0, None)], False)
    return CameraFrame(
        rgb=np.ascontiguousarray(rgb, dtype=np.uint8),
        depth=np.ascontiguousarray(depth),
        intrinsics=np.asarray(cu.get_camera_intrinsic_matrix(sim, camera, size, size), dtype=np.float64),
        cam_to_world=np.asarray(cu.get_camera_extrinsic_matrix(sim, camera), dtype=np.float64),
        robot_mask=np.ascontiguousarray(robot_mask, dtype=bool),
        cue_mask=np.ascontiguousarray(cue_mask, dtype=bool),
    )


def cheap_robot_rendering(model, robot_geoms: np.ndarray, rgba=(0.8, 0.8, 0.82, 1.0)) -> None:
    """Draw the robot with its collision geoms instead of its visual meshes (~180k triangles for the
    Panda: 4x the render cost on llvmpipe). Only geom_group/geom_rgba change: physics is untouched."""
    import mujoco
    for g in np.flatnonzero(robot_geoms):
        if model.geom_group[g] == 1 and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            model.geom_group[g] = 3          # hidden: robosuite renders groups 1 (visual) and 2 only
        elif model.geom_group[g] == 0:
            model.geom_group[g] = 2          # collision geom made visible
            model.geom_rgba[g] = rgba


def geoms_of_bodies(model, body_ids: set[int]) -> np.ndarray:
    """Bool array over geom ids: True where the geom's body is in body_ids (give descendants too)."""
    return np.isin(np.asarray(model.geom_bodyid), np.fromiter(body_ids, dtype=np.int64, count=len(body_ids)))


def subtree_bodies(model, roots: list[int]) -> set[int]:
    """The given bodies and all their descendants (model.body_parentid walks up)."""
    parent = np.asarray(model.body_parentid)
    out = set(roots)
    changed = True
    while changed:  # bodies are few (<200): fixed-point iteration is enough
        changed = False
        for b in range(len(parent)):
            if b not in out and int(parent[b]) in out:
                out.add(b)
                changed = True
    return out
