"""Demonstration files: one HDF5 file per episode (schema_version 1), writer (atomic) and reader.

File layout (T recorded frames in time order, K keyposes, E end effectors, H = W = image size):
  attrs: task (str), seed (int), success (bool), num_eef (int), has_head (bool), schema_version (1)
  /ego, /external (one group per camera), each with
     rgb          (T,H,W,3) uint8    row 0 = top of the image
     depth        (T,H,W)   float32  metric z-depth along the optical axis, metres (pixels that hit
                                     nothing hold the far plane, hundreds of metres: clip by range)
     intrinsics   (T,3,3)   float64  pixel = K @ (x/z, y/z, 1) in OpenCV camera axes
     cam_to_world (T,4,4)   float64  camera (OpenCV: x right, y down, z forward) -> world, metres
     robot_mask   (T,H,W)   bool     robot pixels (excluded from reconstruction)
     cue_mask     (T,H,W)   bool     the task's memory cue (diagnostics only)
  /state: robot state at each frame
     eef_pos (T,E,3) float32 world metres; eef_quat (T,E,4) float32 w-x-y-z world frame;
     closedness (T,E) float32 in [0,1] (1 = closed, the commanded gripper state);
     head_yaw (T,) float32 radians (0 for arm tasks); step (T,) int64 control step of each frame
  /keyposes: keypose 0 = the initial robot state; k >= 1 = the commanded absolute targets
     eef_pos (K,E,3), eef_quat (K,E,4) w-x-y-z, closedness (K,E), head_yaw (K,) float32;
     reached_frame (K,) int64: index of the frame recorded right when keypose k was reached (0 for k=0)
World frame: robosuite's world, metres, z up. Frames are recorded every task.record_every control steps
plus one whenever a keypose is reached. Optional /keyposes/phase (K,) strings label expert phases.
"""
from __future__ import annotations

import io
import json
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from mindmap.atomic import atomic_write_bytes
from mindmap.errors import CorruptFileError

SCHEMA_VERSION = 1
CAMERA_FIELDS = ("rgb", "depth", "intrinsics", "cam_to_world", "robot_mask", "cue_mask")
CAMERA_DTYPES = {"rgb": np.uint8, "depth": np.float32, "intrinsics": np.float64, "cam_to_world": np.float64,
                 "robot_mask": np.bool_, "cue_mask": np.bool_}
_COMPRESSED = ("rgb", "depth", "robot_mask", "cue_mask")  # per-pixel arrays: worth compressing


@dataclass
class CameraSeries:
    """T frames of one camera (see the module docstring for shapes, units and frames)."""
    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: np.ndarray
    cam_to_world: np.ndarray
    robot_mask: np.ndarray
    cue_mask: np.ndarray

    @classmethod
    def from_frames(cls, frames) -> "CameraSeries":
        """Stack a list of api.CameraFrame."""
        return cls(**{f: np.stack([getattr(fr, f) for fr in frames]).astype(CAMERA_DTYPES[f]) for f in CAMERA_FIELDS})

    def __len__(self) -> int:
        return len(self.rgb)


@dataclass
class Episode:
    task: str
    seed: int
    success: bool
    num_eef: int
    has_head: bool
    ego: CameraSeries
    external: CameraSeries | None
    eef_pos: np.ndarray            # (T,E,3) float32 world metres
    eef_quat: np.ndarray           # (T,E,4) float32 w-x-y-z
    closedness: np.ndarray         # (T,E) float32
    head_yaw: np.ndarray           # (T,) float32 radians
    step: np.ndarray               # (T,) int64 control step
    kp_pos: np.ndarray             # (K,E,3)
    kp_quat: np.ndarray            # (K,E,4) w-x-y-z
    kp_closedness: np.ndarray      # (K,E)
    kp_head_yaw: np.ndarray        # (K,)
    reached_frame: np.ndarray      # (K,) int64
    kp_phase: list[str] = field(default_factory=list)   # optional expert phase label per keypose

    @property
    def num_frames(self) -> int:
        return len(self.step)

    @property
    def num_keyposes(self) -> int:
        return len(self.reached_frame)


def episode_differences(a: Episode, b: Episode) -> list[str]:
    """The fields where two episodes differ, camera fields as "ego.depth"; empty when they are bit-identical."""
    def flat(ep: Episode) -> dict:
        out = {}
        for f in fields(ep):
            value = getattr(ep, f.name)
            if isinstance(value, CameraSeries):
                out.update({f"{f.name}.{g.name}": getattr(value, g.name) for g in fields(value)})
            else:
                out[f.name] = value
        return out
    x, y = flat(a), flat(b)
    return [k for k in sorted(x.keys() | y.keys())
            if k not in x or k not in y or not np.array_equal(np.asarray(x[k]), np.asarray(y[k]))]


def episode_from_record(rec, num_eef: int, has_head: bool) -> Episode:
    """Convert a mindmap.tasks.executor.EpisodeRecord (recorded with record=True) into an Episode."""
    def stack(kps, attr):
        return np.stack([np.asarray(getattr(k, attr), dtype=np.float32) for k in kps])
    return Episode(
        task=rec.task, seed=int(rec.seed), success=bool(rec.success), num_eef=num_eef, has_head=has_head,
        ego=CameraSeries.from_frames(rec.ego),
        external=CameraSeries.from_frames(rec.external) if rec.external else None,
        eef_pos=stack(rec.states, "pos"), eef_quat=stack(rec.states, "quat"),
        closedness=stack(rec.states, "closedness"),
        head_yaw=np.array([k.head_yaw for k in rec.states], dtype=np.float32),
        step=np.asarray(rec.frame_steps, dtype=np.int64),
        kp_pos=stack(rec.keyposes, "pos"), kp_quat=stack(rec.keyposes, "quat"),
        kp_closedness=stack(rec.keyposes, "closedness"),
        kp_head_yaw=np.array([k.head_yaw for k in rec.keyposes], dtype=np.float32),
        reached_frame=np.asarray(rec.reached_frame, dtype=np.int64),
        kp_phase=[p or "" for p in rec.keypose_phases])


def _write_camera(group, series: CameraSeries) -> None:
    for name in CAMERA_FIELDS:
        data = np.asarray(getattr(series, name), dtype=CAMERA_DTYPES[name])
        if name in _COMPRESSED:
            group.create_dataset(name, data=data, compression="gzip", compression_opts=4,
                                 chunks=(1,) + data.shape[1:])  # one frame per chunk: cheap random access
        else:
            group.create_dataset(name, data=data)


def write_episode(path: str | Path, ep: Episode) -> Path:
    """Write `ep` to `path` atomically. The HDF5 file is built in memory and written by atomic_write_bytes, so
    a full disk is an OSError with nothing left behind (HDF5 writing to a full disk itself can crash)."""
    import h5py
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    with h5py.File(buffer, "w") as f:
        f.attrs.update(task=ep.task, seed=int(ep.seed), success=bool(ep.success), num_eef=int(ep.num_eef),
                       has_head=bool(ep.has_head), schema_version=SCHEMA_VERSION)
        _write_camera(f.create_group("ego"), ep.ego)
        if ep.external is not None:
            _write_camera(f.create_group("external"), ep.external)
        st = f.create_group("state")
        st["eef_pos"] = np.asarray(ep.eef_pos, np.float32)
        st["eef_quat"] = np.asarray(ep.eef_quat, np.float32)
        st["closedness"] = np.asarray(ep.closedness, np.float32)
        st["head_yaw"] = np.asarray(ep.head_yaw, np.float32)
        st["step"] = np.asarray(ep.step, np.int64)
        kp = f.create_group("keyposes")
        kp["eef_pos"] = np.asarray(ep.kp_pos, np.float32)
        kp["eef_quat"] = np.asarray(ep.kp_quat, np.float32)
        kp["closedness"] = np.asarray(ep.kp_closedness, np.float32)
        kp["head_yaw"] = np.asarray(ep.kp_head_yaw, np.float32)
        kp["reached_frame"] = np.asarray(ep.reached_frame, np.int64)
        if ep.kp_phase:
            kp["phase"] = np.array(ep.kp_phase, dtype=h5py.string_dtype())
    atomic_write_bytes(path, buffer.getvalue())
    return path


def _read_camera(group) -> CameraSeries:
    return CameraSeries(**{name: group[name][()] for name in CAMERA_FIELDS})


def read_seed(path: str | Path) -> int:
    """An episode file's seed, from its attributes alone (read_episode decompresses every frame)."""
    import h5py
    with h5py.File(path, "r") as f:
        return int(f.attrs["seed"])


def read_episode(path: str | Path) -> Episode:
    """The episode in `path`; CorruptFileError naming the file when it cannot be read."""
    try:
        return _read_episode(path)
    except (OSError, KeyError, ValueError) as err:
        raise CorruptFileError(f"{path}: not a readable demo file ({type(err).__name__}: {str(err)[:200]}); "
                               "delete it and rerun: the demos stage rebuilds a missing seed") from None


def _read_episode(path: str | Path) -> Episode:
    import h5py
    with h5py.File(path, "r") as f:
        version = int(f.attrs["schema_version"])
        if version != SCHEMA_VERSION:
            raise ValueError(f"{path}: schema_version {version}, this reader knows {SCHEMA_VERSION}")
        st, kp = f["state"], f["keyposes"]
        return Episode(
            task=str(f.attrs["task"]), seed=int(f.attrs["seed"]), success=bool(f.attrs["success"]),
            num_eef=int(f.attrs["num_eef"]), has_head=bool(f.attrs["has_head"]),
            ego=_read_camera(f["ego"]), external=_read_camera(f["external"]) if "external" in f else None,
            eef_pos=st["eef_pos"][()], eef_quat=st["eef_quat"][()], closedness=st["closedness"][()],
            head_yaw=st["head_yaw"][()], step=st["step"][()],
            kp_pos=kp["eef_pos"][()], kp_quat=kp["eef_quat"][()], kp_closedness=kp["closedness"][()],
            kp_head_yaw=kp["head_yaw"][()], reached_frame=kp["reached_frame"][()],
            kp_phase=[p.decode() if isinstance(p, bytes) else str(p) for p in kp["phase"][()]] if "phase" in kp else [])


def episode_filename(seed: int) -> str:
    return f"episode_{int(seed):07d}.h5"


def list_episodes(directory: str | Path) -> list[Path]:
    """Finished episode files in `directory`, sorted by seed (in-progress .tmp files are skipped)."""
    return sorted(Path(directory).glob("episode_*.h5"))


def load_skipped(out_dir: Path) -> dict[str, str]:
    """{seed as a string: why its expert failed} from out_dir/skipped.json; {} when no seed was skipped."""
    path = out_dir / "skipped.json"
    return json.loads(path.read_text()) if path.exists() else {}
