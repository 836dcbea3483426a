"""The keypoint model: one plain-data description read by encoders, losses, decoder, drawing and metrics."""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from pifhands.errors import UserError
from pifhands.skeletons.anatomy import Anatomy, Arm, Hand, read_anatomy


class KeypointModelError(UserError, ValueError):
    """A keypoint model description is inconsistent (the command line prints it as one line)."""


@dataclass(frozen=True)
class KeypointModel:
    """A skeleton: keypoint names, bones between them and the constants that go with each.

    `bones` are 0-based index pairs (a, b); association fields point from a to b.
    `flip` maps each keypoint to its mirror image under a horizontal flip.
    `pose` is an upright reference pose in arbitrary units (y grows downwards).
    `parts` groups keypoints for per-part metrics (e.g. left_hand, right_hand, body).
    `surface_offset_mm` (optional, one per keypoint): how far the visible skin surface lies in front
    of the joint centre, about the finger's or limb's radius (depth lifting adds it to the depth a
    depth camera measures); `bone_length_mm` (optional, one per bone): a typical adult length of
    each bone (depth lifting rejects depths that would stretch a bone far beyond it). Empty: unknown.
    """

    name: str
    keypoints: tuple[str, ...]
    bones: tuple[tuple[int, int], ...]
    sigmas: tuple[float, ...]
    flip: tuple[int, ...]
    pose: tuple[tuple[float, float], ...]
    score_weights: tuple[float, ...]
    keypoint_colors: tuple[str, ...]
    bone_colors: tuple[str, ...]
    parts: Mapping[str, tuple[int, ...]] = field(default_factory=dict)
    description: str = ""
    surface_offset_mm: tuple[float, ...] = ()
    bone_length_mm: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        validate(self)

    # ---- derived data -------------------------------------------------
    @property
    def n_keypoints(self) -> int:
        return len(self.keypoints)

    @property
    def n_bones(self) -> int:
        return len(self.bones)

    def index(self, name: str) -> int:
        try:
            return self.keypoints.index(name)
        except ValueError:
            raise KeyError(f"keypoint {name!r} is not in model {self.name!r}") from None

    @cached_property
    def anatomy(self) -> Anatomy:
        """Which joints form each hand and arm (`skeletons.anatomy`), read once from the names and parts."""
        return read_anatomy(self.keypoints, self.parts)

    def hands(self) -> tuple[Hand, ...]:
        """The model's hands, in the order of its parts (empty for a model without hands)."""
        return self.anatomy.hands

    def hand(self, side: str | None) -> Hand | None:
        """The hand of a side ('left' / 'right'; None: a side-less hand), or None when the model has none."""
        return self.anatomy.hand(side)

    def arm(self, side: str | None) -> Arm | None:
        """One side's wrist, elbow and shoulder by name (None: the side-less ones), or None when it has none."""
        return self.anatomy.arm(side)

    def sigmas_array(self) -> np.ndarray:
        return np.asarray(self.sigmas, dtype=np.float64)

    def bone_flip(self) -> tuple[np.ndarray, np.ndarray]:
        """For every bone, the index of its mirror bone and whether that bone runs the other way."""
        lookup = {bone: i for i, bone in enumerate(self.bones)}
        target = np.zeros(self.n_bones, dtype=np.int64)
        reverse = np.zeros(self.n_bones, dtype=bool)
        for i, (a, b) in enumerate(self.bones):
            fa, fb = self.flip[a], self.flip[b]
            if (fa, fb) in lookup:
                target[i] = lookup[(fa, fb)]
            elif (fb, fa) in lookup:
                target[i] = lookup[(fb, fa)]
                reverse[i] = True
            else:  # validate() guarantees this cannot happen
                raise KeypointModelError(f"{self.name}: bone {i} has no mirror bone")
        return target, reverse

    # ---- serialisation ------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "description": self.description,
            "keypoints": list(self.keypoints),
            "bones": [[self.keypoints[a], self.keypoints[b]] for a, b in self.bones],
            "sigmas": list(self.sigmas),
            "flip": {self.keypoints[i]: self.keypoints[j] for i, j in enumerate(self.flip) if i != j},
            "pose": [list(p) for p in self.pose],
            "score_weights": list(self.score_weights),
            "keypoint_colors": list(self.keypoint_colors),
            "bone_colors": list(self.bone_colors),
            "parts": {k: [self.keypoints[i] for i in v] for k, v in self.parts.items()},
            **({"surface_offset_mm": list(self.surface_offset_mm)} if self.surface_offset_mm else {}),
            **({"bone_length_mm": list(self.bone_length_mm)} if self.bone_length_mm else {}),
        }


def _check(condition: bool, model_name: str, message: str) -> None:
    if not condition:
        raise KeypointModelError(f"keypoint model {model_name!r}: {message}")


def validate(model: KeypointModel) -> None:
    """Raise KeypointModelError with a clear message if the model is inconsistent."""
    name = model.name
    k = len(model.keypoints)
    _check(bool(name), name, "needs a non-empty name")
    _check(k > 0, name, "has no keypoints")
    _check(len(set(model.keypoints)) == k, name, "keypoint names must be unique")
    for i, (a, b) in enumerate(model.bones):
        _check(0 <= a < k and 0 <= b < k, name, f"bone {i} ({a}, {b}) refers to a keypoint that does not exist")
        _check(a != b, name, f"bone {i} connects keypoint {model.keypoints[a]!r} to itself")
    _check(len(set(model.bones)) == len(model.bones), name, "bones must be unique")
    for field_name in ("sigmas", "flip", "pose", "score_weights", "keypoint_colors"):
        n = len(getattr(model, field_name))
        _check(n == k, name, f"{field_name} has {n} entries, expected one per keypoint ({k})")
    _check(len(model.bone_colors) == len(model.bones), name,
           f"bone_colors has {len(model.bone_colors)} entries, expected one per bone ({len(model.bones)})")
    # array checks, the offender found only on failure: validation stays linear and fast in the joint count
    sigmas, weights = np.asarray(model.sigmas, dtype=np.float64), np.asarray(model.score_weights, dtype=np.float64)
    bad = np.flatnonzero(~(np.isfinite(sigmas) & (sigmas > 0)))
    _check(not bad.size, name, "" if not bad.size else
           f"OKS sigma of {model.keypoints[bad[0]]!r} must be positive, got {model.sigmas[bad[0]]}")
    bad = np.flatnonzero(~(np.isfinite(weights) & (weights >= 0)))
    _check(not bad.size, name, "" if not bad.size else
           f"score weight of {model.keypoints[bad[0]]!r} must be >= 0, got {model.score_weights[bad[0]]}")
    _check(sum(model.score_weights) > 0, name, "score weights must not all be zero")
    for i, j in enumerate(model.flip):
        _check(0 <= j < k, name, f"flip map sends {model.keypoints[i]!r} to index {j}, which does not exist")
    for i, j in enumerate(model.flip):
        _check(model.flip[j] == i, name,
               f"flip map is not an involution: {model.keypoints[i]!r} -> {model.keypoints[j]!r} "
               f"-> {model.keypoints[model.flip[j]]!r}")
    bone_set = set(model.bones)
    for i, (a, b) in enumerate(model.bones):
        fa, fb = model.flip[a], model.flip[b]
        _check((fa, fb) in bone_set or (fb, fa) in bone_set, name,
               f"the mirror of bone {model.keypoints[a]!r}-{model.keypoints[b]!r} "
               f"({model.keypoints[fa]!r}-{model.keypoints[fb]!r}) is not a bone")
    _check(all(len(p) == 2 for p in model.pose) and bool(np.isfinite(np.asarray(model.pose, dtype=np.float64)).all()),
           name, "pose entries must be finite (x, y) pairs")
    for part, idx in model.parts.items():
        _check(all(0 <= i < k for i in idx), name, f"part {part!r} refers to a keypoint that does not exist")
    if model.surface_offset_mm:
        _check(len(model.surface_offset_mm) == k, name,
               f"surface_offset_mm has {len(model.surface_offset_mm)} entries, expected one per keypoint ({k})")
        for kp, v in zip(model.keypoints, model.surface_offset_mm):
            _check(np.isfinite(v) and v >= 0, name, f"surface offset of {kp!r} must be >= 0 mm, got {v}")
    if model.bone_length_mm:
        _check(len(model.bone_length_mm) == len(model.bones), name,
               f"bone_length_mm has {len(model.bone_length_mm)} entries, expected one per bone ({len(model.bones)})")
        for (a, b), v in zip(model.bones, model.bone_length_mm):
            _check(np.isfinite(v) and v > 0, name,
                   f"length of bone {model.keypoints[a]!r}-{model.keypoints[b]!r} must be > 0 mm, got {v}")
    for c in tuple(model.keypoint_colors) + tuple(model.bone_colors):
        _check(isinstance(c, str) and len(c) == 7 and c.startswith("#"), name,
               f"colours must be '#rrggbb' strings, got {c!r}")


def from_dict(data: Mapping[str, Any]) -> KeypointModel:
    """Build a model from its plain-data form (names in bones, flip and parts; see to_dict).

    Anything malformed (a missing field, a bone that is not a pair, a value of the wrong type)
    raises KeypointModelError naming it.
    """
    if not isinstance(data, Mapping):
        raise KeypointModelError(f"a keypoint model description is a JSON object, not {type(data).__name__}")
    name = str(data.get("name", "?"))
    try:
        return _from_dict(data)
    except KeypointModelError:
        raise
    except KeyError as exc:
        raise KeypointModelError(f"keypoint model description {name!r} lacks the field {exc.args[0]!r}") from None
    except (TypeError, ValueError, IndexError) as exc:
        raise KeypointModelError(f"keypoint model {name!r}: malformed description ({exc})") from None


def _list_field(data: Mapping[str, Any], key: str, default: Any = None) -> Any:
    value = data.get(key, default)
    if value is not None and (isinstance(value, (str, bytes)) or not hasattr(value, "__iter__")):
        raise KeypointModelError(f"keypoint model {data.get('name', '?')!r}: {key!r} must be a list, "
                                 f"got {type(value).__name__}")
    return value


def _from_dict(data: Mapping[str, Any]) -> KeypointModel:
    name = str(data["name"])
    raw = _list_field(data, "keypoints")
    if raw is None:
        raise KeyError("keypoints")
    if any(not isinstance(k, str) or not k for k in raw):
        raise KeypointModelError(f"keypoint model {name!r}: keypoint names must be non-empty strings")
    keypoints = tuple(raw)
    dup = sorted(kp for kp, n in Counter(keypoints).items() if n > 1)  # linear: models may hold many joints
    if dup:
        raise KeypointModelError(f"keypoint model {name!r}: keypoint names must be unique; repeated: {', '.join(dup)}")
    index = {kp: i for i, kp in enumerate(keypoints)}

    def idx(kp: Any, where: str) -> int:
        if isinstance(kp, (int, np.integer)) and not isinstance(kp, bool):
            if not 0 <= int(kp) < len(keypoints):
                raise KeypointModelError(f"keypoint model {name!r}: {where} refers to keypoint index {kp}, "
                                         f"which does not exist (there are {len(keypoints)})")
            return int(kp)
        if not isinstance(kp, str) or kp not in index:
            raise KeypointModelError(f"keypoint model {name!r}: {where} names unknown keypoint {kp!r}")
        return index[kp]

    bones = []
    for i, bone in enumerate(_list_field(data, "bones", [])):
        if isinstance(bone, (str, bytes)) or not hasattr(bone, "__len__") or len(bone) != 2:
            raise KeypointModelError(f"keypoint model {name!r}: bone {i} must be a pair of keypoints, got {bone!r}")
        bones.append((idx(bone[0], f"bone {i}"), idx(bone[1], f"bone {i}")))
    bones = tuple(bones)
    flip_spec = data.get("flip", {})
    flip = list(range(len(keypoints)))
    if isinstance(flip_spec, Mapping):
        for a, b in flip_spec.items():
            flip[idx(a, "flip")] = idx(b, "flip")
    else:
        flip = [idx(b, "flip") for b in flip_spec]
    k = len(keypoints)
    sigmas = data.get("sigmas")
    if sigmas is None:
        raise KeypointModelError(f"keypoint model {name!r}: needs OKS 'sigmas', one per keypoint")
    pose = data.get("pose")
    if pose is None:
        raise KeypointModelError(f"keypoint model {name!r}: needs a reference 'pose', one (x, y) per keypoint")
    default_colors = _palette(k)
    return KeypointModel(
        name=name,
        description=str(data.get("description", "")),
        keypoints=keypoints,
        bones=bones,
        sigmas=tuple(float(s) for s in sigmas),
        flip=tuple(flip),
        pose=tuple((float(p[0]), float(p[1])) for p in pose),
        score_weights=tuple(float(w) for w in data.get("score_weights", [1.0] * k)),
        keypoint_colors=tuple(data.get("keypoint_colors", default_colors)),
        bone_colors=tuple(data.get("bone_colors", [default_colors[b] for _, b in bones])),
        parts={str(p): tuple(idx(kp, f"part {p!r}") for kp in kps) for p, kps in data.get("parts", {}).items()},
        surface_offset_mm=tuple(float(v) for v in _list_field(data, "surface_offset_mm", []) or []),
        bone_length_mm=tuple(float(v) for v in _list_field(data, "bone_length_mm", []) or []),
    )


def load(path: str | Path) -> KeypointModel:
    """Read a keypoint model from a JSON file."""
    from pifhands._util.json_file import read_json

    return from_dict(read_json(path, "keypoint model file", KeypointModelError))


def _palette(n: int) -> list[str]:
    colors = []
    for i in range(n):
        hue = (i * 0.61803398875) % 1.0
        r, g, b = _hsv_to_rgb(hue, 0.75, 0.95)
        colors.append(f"#{int(r * 255):02x}{int(g * 255):02x}{int(b * 255):02x}")
    return colors


def _hsv_to_rgb(h: float, s: float, v: float) -> tuple[float, float, float]:
    i = int(h * 6) % 6
    f = h * 6 - int(h * 6)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    return [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i]


def hex_to_bgr(color: str) -> tuple[int, int, int]:
    """'#rrggbb' to an OpenCV BGR tuple."""
    return int(color[5:7], 16), int(color[3:5], 16), int(color[1:3], 16)
