"""Robust image reading: any mode or bit depth to 8-bit RGB, EXIF orientation applied.

`read_image(path)` returns an (H, W, 3) uint8 array or raises `ImageReadError` with a reason
(missing, not a regular file, not an image, truncated, empty, above `MAX_PIXELS`). Grayscale is replicated to three
channels, alpha is composited over mid-grey, 16-bit and float images are rescaled to 0..255.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm", ".gif")
ALPHA_BACKGROUND = 128
#: larger images are refused before they are decoded (a 10000 x 10000 RGB image takes 300 MB)
MAX_PIXELS = 64 * 2 ** 20
PAD_VALUE = (124, 116, 104)  # about the ImageNet mean: padding beyond an image looks like "nothing"


class ImageReadError(Exception):
    """An image file could not be read; the message says why."""


def _to_uint8(arr: np.ndarray) -> np.ndarray:
    if arr.dtype == np.uint8:
        return arr
    a = arr.astype(np.float64)
    finite = np.isfinite(a)
    if not finite.any():
        return np.zeros(arr.shape, dtype=np.uint8)
    a[~finite] = 0.0
    if np.issubdtype(arr.dtype, np.floating) and a.min() >= 0.0 and a.max() <= 1.0:
        return np.round(a * 255).astype(np.uint8)
    hi = 65535.0 if arr.dtype == np.uint16 or a.max() > 255 else 255.0
    if hi > 255 and a.max() < 4096:  # 12-bit data stored in 16 bits: stretch by the real range
        hi = max(float(a.max()), 1.0)
    return np.clip(np.round(a / hi * 255.0), 0, 255).astype(np.uint8)


def read_image(path: str | Path) -> np.ndarray:
    """Read an image file as (H, W, 3) uint8 RGB (see module docstring)."""
    from PIL import Image, ImageOps, UnidentifiedImageError

    p = Path(path)
    if not p.is_file():
        reason = "not a regular file" if p.exists() else "no such file"
        raise ImageReadError(f"{p}: {reason}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)  # the size is checked below
            im_file = Image.open(p)
        with im_file as im:
            if im.width * im.height > MAX_PIXELS:
                raise ImageReadError(f"{p}: {im.width} x {im.height} pixels is above the limit of "
                                     f"{MAX_PIXELS / 1e6:.0f} megapixels; downscale it first")
            if getattr(im, "n_frames", 1) > 1:
                im.seek(0)  # animations: the first frame
            im.load()  # decode now: truncated files fail here
            try:
                im = ImageOps.exif_transpose(im)
            except Exception:  # broken EXIF must not lose the image
                pass
            mode = im.mode
            if mode in ("RGBA", "LA", "PA") or (mode == "P" and "transparency" in im.info):
                rgba = np.asarray(im.convert("RGBA"), dtype=np.float32)
                alpha = rgba[..., 3:4] / 255.0
                rgb = rgba[..., :3] * alpha + ALPHA_BACKGROUND * (1.0 - alpha)
                arr = np.round(rgb).astype(np.uint8)
            elif mode in ("I;16", "I;16B", "I;16L", "I", "F"):
                arr = _to_uint8(np.asarray(im))
            elif mode == "RGB":
                arr = np.asarray(im)
            else:
                arr = np.asarray(im.convert("RGB"))
    except UnidentifiedImageError:
        raise ImageReadError(f"{p}: not a readable image") from None
    except (OSError, ValueError, SyntaxError) as exc:
        raise ImageReadError(f"{p}: {exc}") from None
    except Image.DecompressionBombError as exc:
        raise ImageReadError(f"{p}: {exc}") from None
    except MemoryError:
        raise ImageReadError(f"{p}: not enough memory to decode it; downscale it first") from None
    arr = np.asarray(arr)
    if arr.ndim == 2:
        arr = np.repeat(arr[:, :, None], 3, axis=2)
    if arr.ndim != 3 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ImageReadError(f"{p}: empty image")
    if arr.shape[2] == 1:
        arr = np.repeat(arr, 3, axis=2)
    elif arr.shape[2] > 3:
        arr = arr[:, :, :3]
    return np.ascontiguousarray(_to_uint8(arr))
