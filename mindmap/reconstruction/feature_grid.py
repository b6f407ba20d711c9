"""Sparse voxel grid of feature vectors: a dense brick directory over sparse 8^3 bricks.

Voxel (i,j,k) is the cube [i,i+1) x [j,j+1) x [k,k+1) times voxel_size in world metres, centre
(i+0.5, j+0.5, k+0.5) * voxel_size: the same lattice as open3d's ScalableTSDFVolume. Keys are
int32 in structure-of-arrays layout (3, n). Three levels, all plain numpy (no Python dicts):
- directory: a dense int32 array over the bounding box of the bricks seen so far (brick id or -1);
  it grows when a frame reaches outside it (a brick is 8 cm at 1 cm voxels, so it stays small);
- slots: (bricks, 512) int32, the feature row of each voxel in a brick or -1;
- features: (rows, F) compact rows (float16 by default), grown by 1.5x; only observed voxels
  get a row, so every row holds a real measurement.
"""
from __future__ import annotations

import numpy as np
import torch

BRICK = 8                       # voxels per brick edge
_SHIFT = 3                      # log2(BRICK)
_VOX_PER_BRICK = BRICK ** 3
_MARGIN = 4                     # bricks of slack added on each side when the directory grows
_FP16_MAX = float(np.finfo(np.float16).max)
_TORCH = {np.dtype(np.float16): torch.float16, np.dtype(np.float32): torch.float32}

# 26-neighbourhood offsets (3, 26): the candidates when a vertex's own voxel has no feature.
_NEIGHBOURS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
                        if (i, j, k) != (0, 0, 0)], dtype=np.int32).T


class _Scratch:
    """Per-frame work buffers kept between frames: large fresh temporaries cost page faults
    (the kernel zeroes every new page), which at F=384 was a sizeable share of the fusion time."""

    def __init__(self):
        self._buffers: dict[str, np.ndarray] = {}

    def get(self, name: str, shape: tuple, dtype) -> np.ndarray:
        dtype = np.dtype(dtype)
        size = int(np.prod(shape)) * dtype.itemsize
        buf = self._buffers.get(name)
        if buf is None or buf.nbytes < size:
            buf = self._buffers[name] = np.empty(max(size, 1 << 16), dtype=np.uint8)
        return buf[:size].view(dtype).reshape(shape)


def _referenced(table: np.ndarray, pixel_rows: np.ndarray, scratch: _Scratch):
    """Keep only the table rows that pixel_rows use (when that is a clear saving: a large,
    upsampled feature image of which the voxel centres hit a fraction), remapping pixel_rows."""
    used = np.zeros(len(table), dtype=bool)
    used[pixel_rows] = True
    keep = np.flatnonzero(used)
    if len(keep) > 0.75 * len(table):
        return table, pixel_rows
    remap = np.cumsum(used, dtype=np.int64) - 1
    out = scratch.get("referenced", (len(keep), table.shape[1]), np.float32)
    return np.take(table, keep, axis=0, out=out, mode="clip"), remap[pixel_rows]   # clip: no buffered copy


class FeatureGrid:
    """Feature voxels of edge `voxel_size` metres with `feature_dim` channels stored as `dtype`."""

    def __init__(self, voxel_size: float, feature_dim: int, dtype=np.float16):
        self.voxel_size = float(voxel_size)
        self.feature_dim = int(feature_dim)
        self.dtype = np.dtype(dtype)
        self.reset()

    def reset(self) -> None:
        self._dir = np.full((0, 0, 0), -1, dtype=np.int32)
        self._dir_lo = np.zeros(3, dtype=np.int64)
        self._slots = np.full((0, _VOX_PER_BRICK), -1, dtype=np.int32)
        self._num_bricks = 0
        self._feats = np.zeros((0, self.feature_dim), dtype=self.dtype)
        self._count = 0
        self._scratch = _Scratch()

    # ------------------------------------------------------------------ sizes

    @property
    def num_voxels(self) -> int:
        """Voxels holding a feature."""
        return self._count

    def nbytes(self) -> int:
        """Bytes of the map's arrays (allocated capacity, not just used rows); the per-frame work
        buffers (about one frame's features) are not counted."""
        return self._dir.nbytes + self._slots.nbytes + self._feats.nbytes

    # ------------------------------------------------------------------ addressing

    def _directory_index(self, bricks: np.ndarray) -> np.ndarray:
        """Flat directory index of brick coordinates (3, n) known to lie inside the directory."""
        sy, sz = self._dir.shape[1], self._dir.shape[2]
        rel = bricks - self._dir_lo[:, None]
        return (rel[0] * sy + rel[1]) * sz + rel[2]

    def _grow_directory(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """Make the directory cover brick coordinates lo..hi (inclusive), keeping existing ids."""
        old_lo, old_shape = self._dir_lo, np.array(self._dir.shape)
        if old_shape.prod() > 0:
            if (lo >= old_lo).all() and (hi < old_lo + old_shape).all():
                return
            lo, hi = np.minimum(lo, old_lo), np.maximum(hi, old_lo + old_shape - 1)
        new_lo, new_shape = lo - _MARGIN, hi - lo + 1 + 2 * _MARGIN
        grown = np.full(tuple(new_shape), -1, dtype=np.int32)
        if old_shape.prod() > 0:
            o = old_lo - new_lo
            grown[o[0]:o[0] + old_shape[0], o[1]:o[1] + old_shape[1], o[2]:o[2] + old_shape[2]] = self._dir
        self._dir, self._dir_lo = grown, new_lo

    def _add_bricks(self, count: int) -> np.ndarray:
        """Ids for `count` new bricks, growing the slot table by doubling."""
        need = self._num_bricks + count
        if need > len(self._slots):
            cap = max(need, 2 * len(self._slots), 64)
            slots = np.full((cap, _VOX_PER_BRICK), -1, dtype=np.int32)
            slots[:self._num_bricks] = self._slots[:self._num_bricks]
            self._slots = slots
        ids = np.arange(self._num_bricks, need, dtype=np.int32)
        self._num_bricks = need
        return ids

    def locate(self, keys: np.ndarray, allocate: bool) -> np.ndarray:
        """Flat voxel address (brick id * 512 + offset, int64) of voxel keys (3, n) int32.

        allocate=True creates missing bricks (never feature rows); otherwise keys whose brick does
        not exist get -1.
        """
        bricks = (keys >> _SHIFT).astype(np.int64)  # arithmetic shift = floor division for negatives
        if allocate and keys.shape[1]:
            self._grow_directory(bricks.min(axis=1), bricks.max(axis=1))
        flat_dir = self._dir.ravel()
        if allocate:
            index = self._directory_index(bricks)
            ids = flat_dir[index]
            missing = ids < 0
            if missing.any():
                new = np.unique(index[missing])
                flat_dir[new] = self._add_bricks(len(new))
                ids[missing] = flat_dir[index[missing]]
        else:
            rel = bricks - self._dir_lo[:, None]
            inside = ((rel >= 0) & (rel < np.array(self._dir.shape)[:, None])).all(axis=0)
            ids = np.full(keys.shape[1], -1, dtype=np.int32)
            ids[inside] = flat_dir[self._directory_index(bricks[:, inside])]
        local = ((keys[0] & 7) << 6) | ((keys[1] & 7) << 3) | (keys[2] & 7)
        return np.where(ids >= 0, ids.astype(np.int64) * _VOX_PER_BRICK + local, -1)

    def locate_cells(self, cells: np.ndarray, cell: int, cell_index: np.ndarray, offset: np.ndarray):
        """Flat addresses (int64) of voxels given as (cell, offset) pairs, allocating bricks.

        cells (3, m) int32 keys of `cell`-voxel cubes (cell divides BRICK); voxel i is offset[i]
        (0..cell^3-1, x-major) inside cells[:, cell_index[i]]. One directory lookup per cell."""
        used = np.zeros(cells.shape[1], dtype=bool)
        used[cell_index] = True
        remap = np.cumsum(used) - 1                     # cell index -> index among used cells
        corners = cells[:, used] * cell
        base = self.locate(corners, allocate=True)      # brick id * 512 + the corner's offset
        o = np.stack(np.meshgrid(*[np.arange(cell)] * 3, indexing="ij")).reshape(3, -1)
        # Inside a brick the local index (x<<6 | y<<3 | z) is additive over corner + offset.
        local = (o[0] << 6) | (o[1] << 3) | o[2]
        return base[remap[cell_index]] + local[offset]

    def rows(self, address: np.ndarray) -> np.ndarray:
        """Feature row of each address (-1: no feature yet, or address -1)."""
        out = np.full(len(address), -1, dtype=np.int32)
        ok = address >= 0
        out[ok] = self._slots.ravel()[address[ok]]
        return out

    # ------------------------------------------------------------------ updates

    def _add_rows(self, count: int) -> np.ndarray:
        need = self._count + count
        if need > len(self._feats):
            feats = np.zeros((max(need, len(self._feats) * 3 // 2, 1024), self.feature_dim), self.dtype)
            feats[:self._count] = self._feats[:self._count]
            self._feats = feats
        ids = np.arange(self._count, need, dtype=np.int32)
        self._count = need
        return ids

    def _prepare(self, table: np.ndarray):
        """Measurements (P, F) float32 -> (float32 table, storage-dtype table, finite-row mask or
        None when all rows are usable). Rows with NaN/inf are unusable; finite values beyond
        float16's range are clipped. The cast uses torch: numpy's float16 cast is ~50x slower."""
        if self.dtype == np.float32:
            stored = table
        else:
            stored = self._scratch.get("stored", table.shape, self.dtype)
            torch.from_numpy(stored).copy_(torch.from_numpy(table))    # the cast, into a kept buffer
        if self.dtype == np.float16:
            # exponent all ones (inf/NaN) <=> magnitude bits >= 0x7C00; one kept buffer, one reduction
            magnitude = np.bitwise_and(stored.view(np.uint16), 0x7FFF,
                                       out=self._scratch.get("magnitude", stored.shape, np.uint16))
            bad = magnitude.max(initial=0) >= 0x7C00
        else:
            bad = not np.isfinite(stored).all()
        if not bad:
            return table, stored, None
        finite = np.isfinite(table).all(axis=1)
        limit = _FP16_MAX if self.dtype == np.float16 else float(np.finfo(np.float32).max)
        table = np.clip(np.nan_to_num(table, nan=0.0, posinf=limit, neginf=-limit), -limit, limit)
        return table, torch.from_numpy(table).to(_TORCH[self.dtype]).numpy(), finite

    def _row_view(self, array: np.ndarray) -> np.ndarray:
        """1-D view with one opaque element per feature row: fancy indexing then copies whole rows."""
        return array.view(np.dtype((np.void, self.feature_dim * self.dtype.itemsize))).reshape(-1)

    def fuse(self, address: np.ndarray, table: np.ndarray, pixel_rows: np.ndarray, alpha: float) -> None:
        """f <- alpha * m + (1 - alpha) * f at distinct voxel addresses, the first observation
        copies, with m = table[pixel_rows]: table (P, F) float32, one measurement per feature pixel.
        Entries whose measurement has NaN/inf are skipped."""
        table, pixel_rows = _referenced(np.ascontiguousarray(table, dtype=np.float32), pixel_rows, self._scratch)
        table, stored, finite = self._prepare(table)
        if finite is not None:
            usable = finite[pixel_rows]
            address, pixel_rows = address[usable], pixel_rows[usable]
        rows = self.rows(address)
        new = rows < 0
        if new.any():
            rows[new] = self._add_rows(int(new.sum()))
            self._slots.ravel()[address[new]] = rows[new]
        if alpha == 1.0:
            # Overwrite: copy whole rows of the already-cast feature image.
            source = self._row_view(stored)
            out = self._scratch.get("rows", pixel_rows.shape, source.dtype)
            self._row_view(self._feats)[rows] = np.take(source, pixel_rows, mode="clip", out=out)
            return
        old = self.features(rows)                    # new rows read as zeros; their weight is 1
        weight = np.where(new, np.float32(1.0), np.float32(alpha))[:, None]
        blended = np.take(table, pixel_rows, axis=0)
        blended -= old
        blended *= weight
        blended += old                               # = alpha * m + (1 - alpha) * f
        stored = torch.from_numpy(blended).to(_TORCH[self.dtype]).numpy()
        self._row_view(self._feats)[rows] = self._row_view(stored)

    # ------------------------------------------------------------------ queries

    def features(self, rows: np.ndarray) -> np.ndarray:
        """(n, F) float32 features of rows (all >= 0)."""
        picked = np.take(self._row_view(self._feats), rows).view(self.dtype).reshape(len(rows), self.feature_dim)
        return torch.from_numpy(picked).to(torch.float32).numpy()

    def nearest(self, points: np.ndarray) -> np.ndarray:
        """Row of the nearest feature voxel (by centre) to each world point (n,3), -1 when none
        lies in the point's own voxel or its 26 neighbours."""
        scaled = np.ascontiguousarray(points.T, dtype=np.float64) / self.voxel_size
        keys = np.floor(scaled).astype(np.int32)
        rows = self.rows(self.locate(keys, allocate=False))
        # The own voxel's centre is the nearest of all centres, so search only where it is empty.
        todo = np.flatnonzero(rows < 0)
        if len(todo):
            cand = keys[:, todo, None] + _NEIGHBOURS[:, None, :]              # (3, m, 26)
            cand_rows = self.rows(self.locate(cand.reshape(3, -1), allocate=False)).reshape(len(todo), 26)
            offset = cand + 0.5 - scaled[:, todo, None]
            dist = np.where(cand_rows >= 0, (offset ** 2).sum(axis=0), np.inf)
            best = dist.argmin(axis=1)
            rows[todo] = cand_rows[np.arange(len(todo)), best]               # -1 where all are empty
        return rows
