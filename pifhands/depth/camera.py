"""Pinhole camera intrinsics (with optional OpenCV lens distortion): reading, projection, back-projection.

Pixel coordinates are those of the image as recorded (distorted, when a distortion is given);
`project` applies the distortion and `back_project` removes it, so the two are inverse to each other.
Points are in millimetres in the camera frame: x right, y down, z forward (away from the camera).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from pifhands.errors import UserError

#: the lengths OpenCV accepts for a distortion vector (k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [tx ty]]]])
DISTORTION_LENGTHS = (4, 5, 8, 12, 14)


@dataclass(frozen=True)
class Intrinsics:
    """Focal lengths and principal point in pixels, optional OpenCV distortion, millimetres per depth unit."""

    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] | None = None
    depth_scale_mm: float = 1.0

    def __post_init__(self) -> None:
        for name in ("fx", "fy"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise UserError(f"intrinsics: {name} must be a positive number, got {v}")
        for name in ("cx", "cy"):
            if not math.isfinite(getattr(self, name)):
                raise UserError(f"intrinsics: {name} must be a finite number, got {getattr(self, name)}")
        if not (math.isfinite(self.depth_scale_mm) and self.depth_scale_mm > 0):
            raise UserError(f"intrinsics: depth_scale_mm must be a positive number, got {self.depth_scale_mm}")
        if self.distortion is not None:
            if len(self.distortion) not in DISTORTION_LENGTHS:
                raise UserError(f"intrinsics: distortion has {len(self.distortion)} coefficients; OpenCV takes "
                                f"{', '.join(map(str, DISTORTION_LENGTHS))}")
            if not all(math.isfinite(c) for c in self.distortion):
                raise UserError("intrinsics: distortion coefficients must be finite numbers")

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distorted(self) -> bool:
        return self.distortion is not None and any(c != 0.0 for c in self.distortion)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
                               "depth_scale_mm": self.depth_scale_mm}
        if self.distortion is not None:
            out["distortion"] = list(self.distortion)
        return out


def _number(data: Mapping[str, Any], key: str, source: str, default: float | None = None) -> float:
    if key not in data:
        if default is None:
            raise UserError(f"{source}: intrinsics need {key!r} (a JSON object with fx, fy, cx, cy)")
        return default
    v = data[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise UserError(f"{source}: {key!r} must be a number, got {v!r}")
    return float(v)


def intrinsics_from_dict(data: Any, source: str = "intrinsics") -> Intrinsics:
    """An `Intrinsics` from its JSON object form (fx, fy, cx, cy, optional distortion and depth_scale_mm)."""
    if not isinstance(data, Mapping):
        raise UserError(f"{source}: intrinsics are a JSON object with fx, fy, cx, cy, not {type(data).__name__}")
    known = {"fx", "fy", "cx", "cy", "distortion", "depth_scale_mm", "width", "height"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise UserError(f"{source}: unknown intrinsics field(s) {', '.join(map(repr, unknown))}; "
                        f"known: {', '.join(sorted(known))}")
    distortion = data.get("distortion")
    if distortion is not None:
        if not isinstance(distortion, list) or not all(
                isinstance(c, (int, float)) and not isinstance(c, bool) for c in distortion):
            raise UserError(f"{source}: 'distortion' must be a list of numbers (OpenCV order k1 k2 p1 p2 k3 ...)")
        distortion = tuple(float(c) for c in distortion)
    try:
        return Intrinsics(fx=_number(data, "fx", source), fy=_number(data, "fy", source),
                          cx=_number(data, "cx", source), cy=_number(data, "cy", source),
                          distortion=distortion, depth_scale_mm=_number(data, "depth_scale_mm", source, 1.0))
    except UserError as e:
        message = str(e)
        raise UserError(message if message.startswith(source) else f"{source}: {message}") from None


def read_intrinsics(path: str | Path) -> Intrinsics:
    """Read an intrinsics JSON file; a missing or malformed file raises a one-line UserError."""
    from pifhands._util.json_file import read_json

    path = Path(path)
    data = read_json(path, "intrinsics file")
    return intrinsics_from_dict(data, source=str(path))


def write_intrinsics(path: str | Path, intr: Intrinsics) -> None:
    """Write intrinsics as the JSON object `read_intrinsics` reads (atomically)."""
    from pifhands._util.atomic import write_json_atomic
    write_json_atomic(path, intr.to_dict())


def _as_points(a: np.ndarray, width: int, what: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != width:
        raise ValueError(f"{what} must have shape (N, {width}), got {a.shape}")
    return a


def undistort_points(uv: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Image pixels (N, 2) to the pixels an ideal pinhole camera with the same K would see (via OpenCV)."""
    uv = _as_points(uv, 2, "uv")
    if not intr.distorted or len(uv) == 0:
        return uv.copy()
    import cv2
    # iterate to convergence: OpenCV's default is a fixed 5 iterations, visibly off towards the corners
    out = cv2.undistortPoints(uv.reshape(-1, 1, 2), intr.matrix, np.asarray(intr.distortion, np.float64),
                              R=None, P=intr.matrix,
                              criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10))
    return out.reshape(-1, 2)


def project(points_mm: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Camera-frame points (N, 3) in mm to image pixels (N, 2), lens distortion applied; NaN where z <= 0."""
    p = _as_points(points_mm, 3, "points_mm")
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        xn = np.where(z > 0, p[:, 0] / z, np.nan)
        yn = np.where(z > 0, p[:, 1] / z, np.nan)
    if intr.distorted and len(p):
        import cv2
        ok = np.isfinite(xn) & np.isfinite(yn)
        uv = np.full((len(p), 2), np.nan)
        if ok.any():
            pts = np.stack([xn[ok], yn[ok], np.ones(int(ok.sum()))], axis=1)
            img, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), intr.matrix,
                                       np.asarray(intr.distortion, np.float64))
            uv[ok] = img.reshape(-1, 2)
        return uv
    return np.stack([intr.fx * xn + intr.cx, intr.fy * yn + intr.cy], axis=1)


def back_project(uv: np.ndarray, z_mm: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Image pixels (N, 2) with depths (N,) in mm to camera-frame points (N, 3) in mm.

    x = (u' − cx)·z/fx, y = (v' − cy)·z/fy with (u', v') the undistorted pixel; z is the depth
    along the optical axis (what a depth camera stores). NaN depths give NaN points.
    """
    uv = undistort_points(uv, intr)
    z = np.asarray(z_mm, dtype=np.float64).reshape(-1)
    if len(z) != len(uv):
        raise ValueError(f"z_mm has {len(z)} entries for {len(uv)} pixels")
    x = (uv[:, 0] - intr.cx) * z / intr.fx
    y = (uv[:, 1] - intr.cy) * z / intr.fy
    return np.stack([x, y, z], axis=1)
