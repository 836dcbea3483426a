"""Decoded CIF/CAF fields of many images, computed once and decoded many times.

The threshold grid (`pifhands.evaluation.grid`) decodes the same network output with many decoder
settings; this cache lets the network run once per image.

Storage: per image one array (K·5 + B·9, H, W) in half precision (float16 by default). Positions
are stored *relative to their cell* (x − j·stride, y − i·stride), so that half precision keeps
them to about 1e-3 px instead of the 0.25–0.5 px it would give absolute coordinates of a
641-pixel image; confidences, spreads and scales are stored as they are. Entries stay in memory
until `memory_limit` bytes are used; then (or from the start, when a folder is given) they are
written as `<key>.npy` files and read back as memory maps.

A folder with a `manifest.json` is reused by a later `FieldCache` with the same `fingerprint`
(checkpoint file, size and time, input resizing, precision): the network does not run again.

Example::

    >>> from pifhands.inference import Predictor
    >>> from pifhands.evaluation.fieldcache import FieldCache, fill_from_predictor, decode_entry
    >>> predictor = Predictor("runs/hand/last.pt")                              # doctest: +SKIP
    >>> cache = FieldCache(predictor.model, predictor.net.stride)               # doctest: +SKIP
    >>> fill_from_predictor(cache, predictor, pairs)                            # doctest: +SKIP
    >>> anns = decode_entry(cache, sample.image_id, decoder)                    # doctest: +SKIP
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass, asdict
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from pifhands._util.atomic import write_text_atomic
from pifhands.annotations.sample import Annotation, Sample
from pifhands.decoder import CompositeFieldDecoder, Grown
from pifhands.inference.predictor import ImageFields, Predictor, votes_anywhere
from pifhands.skeletons import KeypointModel, get_model

#: largest magnitude written in half precision (float16 overflows at 65504)
_HALF_MAX = 6.0e4
#: default in-memory budget before entries go to disk
DEFAULT_MEMORY_LIMIT = 512 * 2 ** 20
MANIFEST = "manifest.json"


@dataclass
class FieldEntry:
    """What is known about one cached image besides its fields.

    `fx`, `fy` map network-input pixels back to the original image (x_orig = (x + 0.5) / fx - 0.5);
    `width`, `height` are the original image's size; `grid` the field grid (H, W).
    """

    key: int
    width: int
    height: int
    fx: float
    fy: float
    grid: tuple[int, int]
    network_seconds: float = 0.0
    file: str | None = None  # file name in the cache folder when on disk

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["grid"] = list(self.grid)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "FieldEntry":
        return cls(int(d["key"]), int(d["width"]), int(d["height"]), float(d["fx"]), float(d["fy"]),
                   (int(d["grid"][0]), int(d["grid"][1])), float(d.get("network_seconds", 0.0)), d.get("file"))


def _cell_grid(gh: int, gw: int, stride: int) -> tuple[np.ndarray, np.ndarray]:
    gy, gx = np.mgrid[0:gh, 0:gw].astype(np.float32)
    return gx * stride, gy * stride


def pack_fields(cif: np.ndarray, caf: np.ndarray, stride: int, dtype=np.float16) -> np.ndarray:
    """(K·5 + B·9, H, W) array of `dtype` with positions relative to their cell (see module docstring)."""
    cif = np.array(cif, dtype=np.float32, copy=True)
    caf = np.array(caf, dtype=np.float32, copy=True)
    gh, gw = cif.shape[2:]
    if caf.shape[2:] != (gh, gw):
        raise ValueError(f"CIF grid {cif.shape[2:]} and CAF grid {caf.shape[2:]} differ")
    gx, gy = _cell_grid(gh, gw, stride)
    cif[:, 1] -= gx
    cif[:, 2] -= gy
    for c in (1, 3):
        caf[:, c] -= gx
        caf[:, c + 1] -= gy
    packed = np.concatenate([cif.reshape(-1, gh, gw), caf.reshape(-1, gh, gw)])
    if np.dtype(dtype) == np.float16:
        np.clip(packed, -_HALF_MAX, _HALF_MAX, out=packed)
    return np.ascontiguousarray(packed.astype(dtype))


def unpack_fields(packed: np.ndarray, n_keypoints: int, n_bones: int, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of `pack_fields`: float32 decoded CIF (K, 5, H, W) and CAF (B, 9, H, W)."""
    gh, gw = packed.shape[1:]
    if packed.shape[0] != 5 * n_keypoints + 9 * n_bones:
        raise ValueError(f"cached fields have {packed.shape[0]} channels, expected {5 * n_keypoints + 9 * n_bones}")
    data = np.asarray(packed, dtype=np.float32)
    cif = data[: 5 * n_keypoints].reshape(n_keypoints, 5, gh, gw).copy()
    caf = data[5 * n_keypoints:].reshape(n_bones, 9, gh, gw).copy()
    gx, gy = _cell_grid(gh, gw, stride)
    cif[:, 1] += gx
    cif[:, 2] += gy
    for c in (1, 3):
        caf[:, c] += gx
        caf[:, c + 1] += gy
    return cif, caf


class FieldCache:
    """Decoded fields per image key (the sample's image id), in memory or in a folder.

    Args:
        model: the keypoint model of the fields.
        stride: field stride in pixels.
        directory: keep the entries in this folder (created; reused when its manifest has the
            same `fingerprint`); None: memory first, a temporary folder once `memory_limit` is
            used up (removed by `close()`).
        dtype: storage precision, float16 (default) or float32.
        memory_limit: bytes of in-memory entries before spilling to disk.
        fingerprint: JSON-able description of what produced the fields (see `fingerprint_for`).
    """

    def __init__(self, model: KeypointModel | str, stride: int = 8, directory: str | Path | None = None,
                 dtype=np.float16, memory_limit: int = DEFAULT_MEMORY_LIMIT,
                 fingerprint: dict[str, Any] | None = None) -> None:
        self.model = get_model(model)
        self.stride = int(stride)
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.float16, np.float32):
            raise ValueError(f"field cache precision must be float16 or float32, not {self.dtype}")
        self.memory_limit = int(memory_limit)
        self.fingerprint = dict(fingerprint or {})
        self.fingerprint.update({"model": self.model.name, "stride": self.stride, "dtype": self.dtype.name})
        self.entries: dict[int, FieldEntry] = {}
        self._memory: dict[int, np.ndarray] = {}
        self._memory_bytes = 0
        self._own_dir = directory is None
        self.directory: Path | None = None if directory is None else Path(directory)
        self.reused = 0
        if self.directory is not None:
            self.directory.mkdir(parents=True, exist_ok=True)
            self._adopt_manifest()

    # ---- bookkeeping ---------------------------------------------------------------------------
    def _adopt_manifest(self) -> None:
        path = self.directory / MANIFEST
        if not path.is_file():
            return
        try:
            manifest = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            return
        if manifest.get("fingerprint") != json.loads(json.dumps(self.fingerprint)):
            # fields of another checkpoint or resizing: start afresh
            for d in manifest.get("entries", []):
                f = self.directory / str(d.get("file") or "")
                if d.get("file") and f.is_file():
                    f.unlink()
            path.unlink()
            return
        for d in manifest.get("entries", []):
            e = FieldEntry.from_dict(d)
            if e.file and (self.directory / e.file).is_file():
                self.entries[e.key] = e
        self.reused = len(self.entries)

    def write_manifest(self) -> None:
        """Record the on-disk entries so that a later cache with the same fingerprint reuses them."""
        if self.directory is None or self._own_dir:
            return
        entries = [e.to_dict() for e in self.entries.values() if e.file]
        write_text_atomic(self.directory / MANIFEST,
                          json.dumps({"fingerprint": self.fingerprint, "entries": entries}))

    def __contains__(self, key: int) -> bool:
        return int(key) in self.entries

    def __len__(self) -> int:
        return len(self.entries)

    def keys(self) -> list[int]:
        return list(self.entries)

    @property
    def memory_bytes(self) -> int:
        return self._memory_bytes

    @property
    def disk_entries(self) -> int:
        return sum(1 for e in self.entries.values() if e.file)

    def _spill_dir(self) -> Path:
        if self.directory is None:
            self.directory = Path(tempfile.mkdtemp(prefix="pifhands-fields-"))
        return self.directory

    # ---- entries -------------------------------------------------------------------------------
    def put(self, key: int, cif: np.ndarray, caf: np.ndarray, *, width: int, height: int, fx: float = 1.0,
            fy: float = 1.0, network_seconds: float = 0.0) -> FieldEntry:
        """Store the decoded fields of image `key` (original size width x height; see FieldEntry)."""
        key = int(key)
        if cif.shape[0] != self.model.n_keypoints or caf.shape[0] != self.model.n_bones:
            raise ValueError(f"fields do not match keypoint model {self.model.name!r}")
        packed = pack_fields(cif, caf, self.stride, self.dtype)
        entry = FieldEntry(key, int(width), int(height), float(fx), float(fy), tuple(packed.shape[1:]),
                           float(network_seconds))
        self._drop(key)
        to_disk = (not self._own_dir) or self._memory_bytes + packed.nbytes > self.memory_limit
        if to_disk:
            folder = self._spill_dir()
            name = f"{key}.npy"
            fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=folder)
            try:
                with os.fdopen(fd, "wb") as fh:
                    np.save(fh, packed)
                os.replace(tmp, folder / name)
            except BaseException:
                if os.path.exists(tmp):
                    os.unlink(tmp)
                raise
            entry.file = name
        else:
            self._memory[key] = packed
            self._memory_bytes += packed.nbytes
        self.entries[key] = entry
        return entry

    def _drop(self, key: int) -> None:
        old = self._memory.pop(key, None)
        if old is not None:
            self._memory_bytes -= old.nbytes
        self.entries.pop(key, None)

    def packed(self, key: int) -> np.ndarray:
        """The stored array of `key` (a read-only memory map when on disk)."""
        key = int(key)
        entry = self.entries[key]
        if entry.file is None:
            return self._memory[key]
        return np.load(self._spill_dir() / entry.file, mmap_mode="r")

    def get(self, key: int) -> tuple[np.ndarray, np.ndarray]:
        """float32 decoded CIF (K, 5, H, W) and CAF (B, 9, H, W) of image `key`."""
        return unpack_fields(self.packed(key), self.model.n_keypoints, self.model.n_bones, self.stride)

    def entry(self, key: int) -> FieldEntry:
        return self.entries[int(key)]

    def close(self) -> None:
        """Write the manifest of a named folder, or remove the temporary one."""
        if self.directory is not None and self._own_dir:
            shutil.rmtree(self.directory, ignore_errors=True)
            self.directory = None
            self.entries = {k: e for k, e in self.entries.items() if e.file is None}
        else:
            self.write_manifest()

    def __enter__(self) -> "FieldCache":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---- filling -------------------------------------------------------------------------------------
def fingerprint_for(checkpoint: Any, long_edge: int | None = None, scale: float | None = None,
                    use_ema: bool = True) -> dict[str, Any]:
    """What makes two field caches interchangeable: the checkpoint file and the input resizing."""
    out: dict[str, Any] = {"long_edge": long_edge, "scale": scale, "use_ema": bool(use_ema)}
    if isinstance(checkpoint, (str, Path)):
        p = Path(checkpoint).resolve()
        st = p.stat()
        out.update({"checkpoint": str(p), "size": st.st_size, "mtime_ns": st.st_mtime_ns})
    else:
        out["checkpoint"] = f"in-memory {type(checkpoint).__name__} {id(checkpoint)}"
    return out


def network_fields(predictor: Predictor, image: np.ndarray) -> tuple[ImageFields, float]:
    """Decoded fields of one RGB image exactly as `Predictor` computes them before decoding
    (its public `preprocess` and `forward` steps), and the network seconds."""
    fields, seconds = predictor.forward(predictor.preprocess([image]))
    return fields[0], seconds


def fill_from_predictor(cache: FieldCache, predictor: Predictor, pairs: Iterable[tuple[np.ndarray, Sample]],
                        progress: Callable[[Iterable], Iterable] | None = None) -> list[Sample]:
    """Run the predictor's network once per (image, sample) pair not yet cached; returns the samples.

    Keys are the samples' image ids (they must be unique).
    """
    samples: list[Sample] = []
    seen: set[int] = set()
    it = pairs if progress is None else progress(pairs)
    for image, sample in it:
        key = int(sample.image_id)
        if key in seen:
            raise ValueError(f"image id {key} occurs twice; the field cache needs unique image ids")
        seen.add(key)
        samples.append(sample)
        if key in cache:
            continue
        f, seconds = network_fields(predictor, image)
        cache.put(key, f.cif, f.caf, width=f.width, height=f.height, fx=f.fx, fy=f.fy, network_seconds=seconds)
    cache.write_manifest()
    return samples


def fill_from_oracle(cache: FieldCache, samples: Iterable[Sample], noise: float = 0.0, seed: int = 0,
                     field_config=None, jitter: float = 0.0, dim: float = 1.0) -> list[Sample]:
    """Fill the cache with the oracle's fields (ground truth encoded, optionally with noise), as
    `pifhands eval --oracle --oracle-noise` makes them (same canvas, same per-image noise seed).

    `jitter` and `dim` imitate a network that is not there yet: every regressed position
    (CIF x, y; CAF both ends) moves by Gaussian noise of `jitter` px, and each image's
    confidences are scaled by one factor drawn log-uniformly from [dim, 1]. The draws come from
    numpy.random.default_rng([seed, image id, 1]), after and apart from the oracle's noise.
    """
    from pifhands.fields.encoder import encode_sample
    from pifhands.fields.oracle import canvas_size, targets_to_fields
    from pifhands.fields.meta import FieldConfig

    if not 0.0 < dim <= 1.0:
        raise ValueError(f"dim must lie in (0, 1], got {dim}")
    field_config = field_config or FieldConfig(stride=cache.stride)
    out = []
    for s in samples:
        width, height = canvas_size(s, field_config.stride)
        targets = encode_sample(s, width, height, config=field_config)
        rng = np.random.default_rng([seed, int(s.image_id)])
        cif, caf = targets_to_fields(targets, field_config.stride, rng=rng, noise=noise)
        if jitter > 0 or dim < 1:
            rng = np.random.default_rng([seed, int(s.image_id), 1])
            if jitter > 0:
                cif[:, 1:3] += rng.normal(0.0, jitter, cif[:, 1:3].shape).astype(np.float32)
                caf[:, 1:5] += rng.normal(0.0, jitter, caf[:, 1:5].shape).astype(np.float32)
            factor = np.float32(np.exp(rng.uniform(np.log(max(dim, 1e-6)), 0.0))) if dim < 1 else np.float32(1.0)
            cif[:, 0] *= factor
            caf[:, 0] *= factor
        cache.put(int(s.image_id), cif, caf, width=s.width, height=s.height)
        out.append(s)
    return out


# ---- decoding --------------------------------------------------------------------------------------
def to_original(annotations: list[Annotation], entry: FieldEntry) -> list[Annotation]:
    """Map decoded keypoints from network-input pixels to the original image (in place), as Predictor does."""
    return Predictor.to_original(annotations, entry.fx, entry.fy)


def decode_entry(cache: FieldCache, key: int, decoder: CompositeFieldDecoder) -> list[Annotation]:
    """Decode one cached image with a `CompositeFieldDecoder`; keypoints in original pixels.

    Images whose CIF confidence nowhere reaches the decoder's `cif_threshold` give no instances
    without decoding, as in `Predictor`.
    """
    cif, caf = cache.get(key)
    if not votes_anywhere(cif, decoder.config):
        return []
    return to_original(decoder.decode(cif, caf), cache.entry(key))


def grow_entry(cache: FieldCache, key: int, decoder: CompositeFieldDecoder) -> Grown | None:
    """The decoder's grown instances (`Grown`) for one cached image; None where its CIF
    confidence nowhere reaches `cif_threshold` (no instances, as in `decode_entry`)."""
    cif, caf = cache.get(key)
    if not votes_anywhere(cif, decoder.config):
        return None
    return decoder.grow(cif, caf)


def finish_entry(cache: FieldCache, key: int, decoder: CompositeFieldDecoder, grown: Grown | None,
                 seed_threshold: float | None = None, keep_all: bool = False) -> list[Annotation]:
    """Scored, thresholded annotations (original pixels) from `grow_entry`'s result
    (`keep_all`: not cut to the decoder's `max_instances`, see `CompositeFieldDecoder.finish`)."""
    if grown is None:
        return []
    return to_original(decoder.finish(grown, seed_threshold, keep_all), cache.entry(key))
