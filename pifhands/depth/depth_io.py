"""Depth maps on disk: 16-bit PNG (one unit = `Intrinsics.depth_scale_mm` mm, 1 mm by default), 0 = no reading.

In memory a depth map is an (H, W) float64 array in millimetres along the optical axis, NaN where
the camera gave no reading. `.npy` files (a 2D array of any numeric type, in the same units) are
read too.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from pifhands._util.atomic import write_bytes_atomic
from pifhands.errors import UserError

DEPTH_SUFFIXES = (".png", ".npy")
#: the largest depth a 16-bit map can hold, in units
MAX_UNITS = 65535


def _raw(path: Path) -> np.ndarray:
    if not path.is_file():
        raise UserError(f"depth map {path} does not exist" if not path.exists() else f"depth map {path} is not a file")
    if path.suffix.lower() == ".npy":
        try:
            raw = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise UserError(f"cannot read depth map {path}: {e}") from None
        if not (np.issubdtype(raw.dtype, np.integer) or np.issubdtype(raw.dtype, np.floating)):
            raise UserError(f"depth map {path}: a .npy depth map holds numbers, not {raw.dtype}")
        return raw
    import cv2
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise UserError(f"depth map {path} is not a readable image (a 16-bit PNG is expected)")
    return raw


def read_depth(path: str | Path, depth_scale_mm: float = 1.0,
               size: tuple[int, int] | None = None) -> np.ndarray:
    """A depth map in mm (H, W) float64, NaN where it holds 0 (or a non-finite value).

    `size` (width, height), when given, must match the map. An 8-bit or colour image, or a map of
    the wrong size, raises a one-line UserError.
    """
    path = Path(path)
    raw = _raw(path)
    if raw.ndim == 3 and raw.shape[2] == 1:
        raw = raw[:, :, 0]
    if raw.ndim != 2:
        raise UserError(f"depth map {path}: expected one channel, got an array of shape {raw.shape} "
                        "(a depth map is a single-channel 16-bit PNG)")
    if path.suffix.lower() != ".npy" and raw.dtype != np.uint16:
        raise UserError(f"depth map {path}: expected 16-bit values, got {raw.dtype} "
                        "(8-bit images cannot hold depth in mm; write a 16-bit PNG)")
    if size is not None and (raw.shape[1], raw.shape[0]) != tuple(size):
        raise UserError(f"depth map {path} is {raw.shape[1]} x {raw.shape[0]} px but its image is "
                        f"{size[0]} x {size[1]} px (depth must be registered to the image)")
    depth = raw.astype(np.float64) * float(depth_scale_mm)
    depth[~np.isfinite(depth) | (raw <= 0)] = np.nan
    return depth


def encode_depth_png(depth_mm: np.ndarray, depth_scale_mm: float = 1.0) -> bytes:
    """16-bit PNG bytes of a depth map in mm (NaN, <= 0 and values beyond the 16-bit range become 0)."""
    import cv2
    d = np.asarray(depth_mm, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"a depth map is 2D, got shape {d.shape}")
    units = np.round(np.where(np.isfinite(d), d, 0.0) / float(depth_scale_mm))
    units[(units <= 0) | (units > MAX_UNITS)] = 0
    ok, buf = cv2.imencode(".png", units.astype(np.uint16))
    if not ok:
        raise RuntimeError("PNG encoding of a depth map failed")
    return buf.tobytes()


def write_depth(path: str | Path, depth_mm: np.ndarray, depth_scale_mm: float = 1.0) -> Path:
    """Write a depth map in mm as a 16-bit PNG, atomically."""
    return write_bytes_atomic(path, encode_depth_png(depth_mm, depth_scale_mm))
