"""One episode as a rerun recording (`.rrd`): what the robot saw, what the map held, where the policy looked and
what it chose, on the episode's `step` timeline (the control step). Needs the `viz` extra (rerun-sdk).

Entities (world = robosuite's world frame, metres, z up; cameras OpenCV: x right, y down, z forward):
  world                          view coordinates right-handed, z up
  world/<camera>                 the camera's pose (camera -> world) and pinhole; <camera> = ego_camera,
  world/<camera>/rgb|depth|cue     external_camera; its image, metric depth and memory-cue mask
  world/map/rgb|features         the featurized reconstruction at each decision, by fused colour and by feature PCA
  world/tokens/map|camera|external  the tokens the policy read, coloured by the first cross-attention's weight
  world/keypose/policy|expert    the chosen (or demonstrated) next keypose per end effector, as a gripper frame
  world/eef/path|now             the end-effector path so far and now
  world/cue                      the memory cue's bodies (privileged: for the viewer only)
  plots/gripper/<eef>, plots/cue_in_view, plots/attention_on_map
  episode                        task, variant, seed, outcome and failure reason (markdown)
The file is written to a hidden `.partial` name and renamed when the episode ends: a `.rrd` is always whole.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mindmap.errors import MissingDependencyError
from mindmap.geometry import mat_from_quat_wxyz

RERUN_VERSION = "0.47.0"  # the version the entity layout and the read-back tests were written against
INSTALL_HINT = 'pip install -e ".[viz]"'
TIMELINE = "step"
EEF_NAMES = {1: ("hand",), 2: ("right", "left")}
CUE_CLASS = 1
AXIS_LENGTH = 0.05  # metres: the drawn length of a keypose's gripper axes


def import_rerun():
    """rerun, or a MissingDependencyError with the install command."""
    try:
        import rerun
    except ImportError as err:
        raise MissingDependencyError(f"recordings need rerun-sdk=={RERUN_VERSION}, which is not installed: "
                                     f"{INSTALL_HINT}") from err
    return rerun


def blueprint(workspace, external: bool):
    """The viewer's layout. Left: the world, the map by fused colour with the tokens by attention, seen from behind
    and above the robot. Right: the ego camera (RGB with the cue's pixels, depth), the external camera if any, the
    map by feature PCA, the plots and the outcome."""
    import rerun.blueprint as rrb
    box = np.asarray(workspace, np.float64)
    centre = (box[:3] + box[3:]) / 2
    eye = rrb.EyeControls3D(position=centre + np.array([-0.9, -0.7, 0.7]), look_target=centre, eye_up=[0, 0, 1])
    hidden_in_3d = ["- $origin/map/features"] + [f"- $origin/{c}/{i}" for c in ("ego_camera", "external_camera")
                                                 for i in ("depth", "cue")]
    cameras = [rrb.Spatial2DView(origin="world/ego_camera", contents=["$origin/rgb", "$origin/cue"],
                                 name="ego camera (cue pixels tinted)"),
               rrb.Spatial2DView(origin="world/ego_camera", contents="$origin/depth", name="ego depth (m)")]
    if external:
        cameras.append(rrb.Spatial2DView(origin="world/external_camera", contents="$origin/rgb",
                                         name="external camera"))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", contents=["+ $origin/**", *hidden_in_3d], eye_controls=eye,
                              name="world (metres): map by colour, tokens by attention"),
            rrb.Vertical(rrb.Horizontal(*cameras),
                         rrb.Spatial3DView(origin="world", eye_controls=eye, name="map by feature PCA",
                                           contents=["$origin/map/features", "$origin/eef/**", "$origin/keypose/**"]),
                         rrb.TimeSeriesView(origin="plots", name="gripper, cue in view, attention on the map"),
                         rrb.TextDocumentView(origin="episode", name="episode"),
                         row_shares=[2, 2, 1.5, 0.8]),
            column_shares=[3, 2]),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"), collapse_panels=True)


def attention_colours(weights: np.ndarray) -> np.ndarray:
    """(N,) attention weights -> (N,3) uint8 colours on matplotlib's inferno map, the strongest token brightest."""
    from matplotlib import colormaps
    top = float(weights.max()) if len(weights) else 0.0
    return (colormaps["inferno"](weights / top if top > 0 else weights)[:, :3] * 255).astype(np.uint8)


class EpisodeRecording:
    """Writes one episode to `path` (.rrd). Every method logs at the control step `step`. The layout frames the task's
    workspace box and shows an external camera view when `external`; depth beyond `depth_max` metres (rays that hit
    nothing) is logged as missing."""

    def __init__(self, path: str | Path, application: str, name: str, num_eef: int, workspace, external: bool,
                 depth_max: float):
        rr = import_rerun()
        self.rr, self.path, self.eefs = rr, Path(path), EEF_NAMES[num_eef]
        self.partial = self.path.with_name(f".{self.path.name}.partial")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.stream = rr.RecordingStream(application, recording_id=name)
        rr.set_log_time_enabled(False, recording=self.stream)  # one timeline, the control step: no wall clock
        self.depth_max = depth_max
        self.stream.save(str(self.partial), default_blueprint=blueprint(workspace, external))
        self.stream.send_recording_name(name)
        self.stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.stream.log("world", rr.AnnotationContext([(CUE_CLASS, "memory cue", (0, 190, 255))]), static=True)
        self.path_so_far: list[np.ndarray] = []

    def at(self, step: int) -> None:
        self.stream.set_time(TIMELINE, sequence=int(step))

    def camera(self, step: int, name: str, frame) -> None:
        """A CameraFrame (mindmap.tasks.api) under world/<name>: pose, pinhole, RGB, depth and the cue's pixels."""
        rr = self.rr
        self.at(step)
        h, w = frame.depth.shape
        self.stream.log(f"world/{name}", rr.Transform3D(translation=frame.cam_to_world[:3, 3],
                                                        mat3x3=frame.cam_to_world[:3, :3]),
                        rr.Pinhole(image_from_camera=frame.intrinsics, resolution=[w, h],
                                   camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.1))
        self.stream.log(f"world/{name}/rgb", rr.Image(frame.rgb))
        depth = np.where(frame.depth <= self.depth_max, frame.depth, 0.0).astype(np.float32)  # 0: no depth (the sky)
        self.stream.log(f"world/{name}/depth", rr.DepthImage(depth, meter=1.0))
        self.stream.log(f"world/{name}/cue", rr.SegmentationImage(np.asarray(frame.cue_mask, np.uint8) * CUE_CLASS,
                                                                  opacity=0.5))

    def robot(self, step: int, pos: np.ndarray, closedness: np.ndarray) -> None:
        """End-effector positions (E,3) world metres and gripper closedness (E,) in [0,1] now."""
        rr = self.rr
        self.at(step)
        self.path_so_far.append(np.asarray(pos, np.float32))
        path = np.stack(self.path_so_far, axis=1)  # (E, T, 3)
        self.stream.log("world/eef/path", rr.LineStrips3D(path, radii=0.002, labels=list(self.eefs)))
        self.stream.log("world/eef/now", rr.Points3D(pos, radii=0.008, colors=(40, 110, 255)))
        for eef, value in zip(self.eefs, closedness):
            self.stream.log(f"plots/gripper/{eef}", rr.Scalars(float(value)))

    def cue(self, step: int, positions: np.ndarray, in_view: bool) -> None:
        """The cue bodies' positions (M,3) (bright when the ego camera shows the cue, grey when it does not)."""
        rr = self.rr
        self.at(step)
        self.stream.log("plots/cue_in_view", rr.Scalars(float(in_view)))
        if len(positions):
            colour = (0, 190, 255) if in_view else (150, 150, 150)
            self.stream.log("world/cue", rr.Points3D(positions, radii=0.015, colors=colour,
                                                     labels="cue in view" if in_view else "cue (out of view)"))

    def reconstruction(self, step: int, verts: np.ndarray, rgb: np.ndarray, pca_rgb: np.ndarray) -> None:
        """Map vertices (N,3) world metres with fused colours and feature-PCA colours (N,3) in [0,1]."""
        rr = self.rr
        self.at(step)
        self.stream.log("world/map/rgb", rr.Points3D(verts, colors=np.asarray(rgb, np.float32), radii=0.004))
        self.stream.log("world/map/features", rr.Points3D(verts, colors=np.asarray(pca_rgb, np.float32), radii=0.004))

    def tokens(self, step: int, stream: str, xyz: np.ndarray, weights: np.ndarray | None) -> None:
        """The valid tokens (N,3) of one stream; with weights (N,) coloured by them and sized by them."""
        rr = self.rr
        self.at(step)
        if weights is None:
            self.stream.log(f"world/tokens/{stream}", rr.Points3D(xyz, radii=0.006, colors=(200, 200, 200)))
            return
        top = float(weights.max()) if len(weights) else 1.0
        self.stream.log(f"world/tokens/{stream}",
                        rr.Points3D(xyz, colors=attention_colours(weights),
                                    radii=0.004 + 0.012 * weights / (top if top > 0 else 1.0)),
                        rr.AnyValues(attention=np.asarray(weights, np.float32)))

    def attention_share(self, step: int, share: float) -> None:
        self.at(step)
        self.stream.log("plots/attention_on_map", self.rr.Scalars(float(share)))

    def keypose(self, step: int, who: str, pos: np.ndarray, quat: np.ndarray, closedness: np.ndarray) -> None:
        """A next keypose (`who` = policy or expert): per end effector a frame (w-x-y-z quaternion) and a point
        labelled close (green) or open (red)."""
        rr = self.rr
        self.at(step)
        closed = np.asarray(closedness) > 0.5
        for eef, p, q in zip(self.eefs, pos, quat):
            self.stream.log(f"world/keypose/{who}/{eef}", rr.Transform3D(translation=p, mat3x3=mat_from_quat_wxyz(q)),
                            rr.TransformAxes3D(AXIS_LENGTH))
        colours = [(40, 220, 60) if c else (230, 40, 40) for c in closed]
        labels = [f"{who}: {'close' if c else 'open'}" for c in closed]
        self.stream.log(f"world/keypose/{who}", rr.Points3D(pos, radii=0.012, colors=colours, labels=labels))

    def outcome(self, step: int, headline: str, details: dict) -> None:
        """The episode's outcome in one bold line, then its details (task, variant, seeds, ...) as `key: value`."""
        self.at(step)
        text = f"**{headline}**\n\n" + " · ".join(f"{k}: {v}" for k, v in details.items())
        self.stream.log("episode", self.rr.TextDocument(text, media_type=self.rr.MediaType.MARKDOWN))

    def close(self) -> Path:
        """Flush and publish the recording under its final name."""
        self.stream.flush()
        self.stream.disconnect()
        os.replace(self.partial, self.path)
        return self.path

    def abandon(self) -> None:
        """Drop the partial file of an episode that did not end (an error or an interrupt)."""
        self.stream.disconnect()
        self.partial.unlink(missing_ok=True)
