"""Every file pifhands writes, in one self-describing format: kind, format version, meta, payload.

A PyTorch artefact is a plain dict, read with ``torch.load(..., weights_only=True)``::

    {"format": "pifhands-<kind>", "format_version": N, "pifhands_version": "0.1.0",
     "meta": {...plain data: strings, numbers, lists, dicts...},
     <payload entries>: tensors, dicts of tensors, plain data, other artefacts' dicts}

The kinds and the format version each is written in (`KINDS`):

- ``checkpoint`` (1): a pose network; meta = keypoint model (name and full definition), network
  config, recipe; payload = ``state_dict``, ``ema_state_dict``, ``train_state`` and, in a run's
  ``last.pt``, ``hand_zoom`` (a ``hand-zoom`` artefact's dict, nested);
- ``hand-zoom`` (1): the hand zoom network; meta = its config, mean pose, box sizes; payload =
  ``state_dict``;
- ``lifter`` (2): the learned 2D -> 3D lifter; meta = network name and config, skeleton,
  normalisation, hand size, training summary; payload = ``state_dict``;
- ``onnx`` (1): an exported pose network. The envelope and the meta travel in the ONNX model's
  ``metadata_props`` (strings): ``format``, ``format_version``, ``pifhands_version``, one entry per
  meta key (strings as they are, other values as JSON, their keys listed in ``json_keys``).

`write_artefact` writes a PyTorch artefact atomically; `read_artefact` reads either kind of
file into an `Artefact` (`artefact_from_dict` and `artefact_from_props` read one held in memory),
with one version check and one set of messages. Files written before this format still load:
lifter files with ``version`` and their meta at the top level, and ONNX models whose metadata
strings predate ``json_keys``.

    >>> write_artefact("lifter.pt", "lifter", {"name": "lifter-graph"}, {"state_dict": {}})  # doctest: +SKIP
    >>> read_artefact("lifter.pt", "lifter").meta["name"]                                   # doctest: +SKIP
    'lifter-graph'
"""
from __future__ import annotations

import io
import json
import pickle
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import torch

from pifhands import __version__
from pifhands._util.atomic import write_atomic
from pifhands.errors import UserError

PREFIX = "pifhands-"
#: the entries of the envelope; a payload entry may not take these names
ENVELOPE_KEYS = ("format", "format_version", "pifhands_version", "meta")
#: the ONNX metadata entry that names the meta keys whose values are JSON
JSON_KEYS_PROP = "json_keys"


@dataclass(frozen=True)
class Kind:
    """What a kind of artefact is called in messages, the format version written now, and how to use it."""

    name: str
    version: int
    description: str
    use: str


KINDS: dict[str, Kind] = {k.name: k for k in (
    Kind("checkpoint", 1, "pose checkpoint",
         "give it as --checkpoint (pifhands.load_network, pifhands.read_checkpoint)"),
    Kind("hand-zoom", 1, "hand zoom network",
         "prediction reads it from the run's last.pt (HandZoom.from_file, HandZoom.from_state)"),
    Kind("lifter", 2, "lifter file",
         "give it as --lifter (pifhands.lifter.checkpoint.load_lifter)"),
    Kind("onnx", 1, "ONNX model",
         "give it as --onnx with --backend onnxruntime (pifhands.inference.backends.OnnxRuntimeBackend)"),
)}

#: ONNX metadata written before `json_keys`: how to read its strings back (other keys stay strings)
_LEGACY_ONNX_TYPES: dict[str, Any] = {"keypoint_model_data": json.loads, "network": json.loads, "decoder": json.loads,
                                      "recipe_decoder": json.loads,
                                      "n_keypoints": int, "n_bones": int, "stride": int, "opset": int,
                                      "base_scale": float}


@dataclass(frozen=True)
class Artefact:
    """One artefact: its kind, the format version it was written in, its meta and its payload.

    `format_version` is the file's; the reader has already brought older layouts to the current
    meta and payload shape. `pifhands_version` is the writer's ("" where older files lack it)."""

    kind: str
    format_version: int
    meta: dict[str, Any]
    payload: dict[str, Any] = field(default_factory=dict)
    pifhands_version: str = ""
    source: str = ""

    def to_dict(self) -> dict[str, Any]:
        """The artefact as the dict a file of its kind holds (the current layout)."""
        return {"format": PREFIX + self.kind, "format_version": self.format_version,
                "pifhands_version": self.pifhands_version, "meta": dict(self.meta), **self.payload}


def _kind(kind: str) -> Kind:
    if kind not in KINDS:
        raise ValueError(f"unknown artefact kind {kind!r}; known: {', '.join(KINDS)}")
    return KINDS[kind]


def _version_to_write(kind: str, format_version: int | None) -> int:
    current = _kind(kind).version
    if format_version is None:
        return current
    if not isinstance(format_version, int) or not 1 <= format_version <= current:
        raise ValueError(f"a {kind} artefact is written in format 1 to {current}, not {format_version!r}")
    return format_version


def artefact_dict(kind: str, meta: Mapping[str, Any], payload: Mapping[str, Any] | None = None,
                  format_version: int | None = None) -> dict[str, Any]:
    """The dict of an artefact (what `write_artefact` saves; also an entry nested inside another artefact)."""
    payload = dict(payload or {})
    clash = sorted(set(payload) & set(ENVELOPE_KEYS))
    if clash:
        raise ValueError(f"payload entries {clash} take the names of the artefact's envelope")
    if not isinstance(meta, Mapping):
        raise ValueError(f"an artefact's meta is a mapping, not {type(meta).__name__}")
    return Artefact(kind, _version_to_write(kind, format_version), dict(meta), payload, __version__).to_dict()


def _free_mib(folder: Path) -> float | None:
    try:
        return shutil.disk_usage(folder).free / 2 ** 20
    except OSError:
        return None


def save_torch_atomic(obj: Any, path: str | Path, what: str = "checkpoint") -> None:
    """torch.save to a temporary file, synced, then renamed into place.

    A failed write (a full disk gives OSError 28, or torch's "unexpected pos") leaves the previous
    file as it was and no temporary file, and raises a UserError naming the file and the free space.
    """
    path = Path(path)
    try:
        write_atomic(path, lambda fh: torch.save(obj, fh), mode="wb", sync=True)
    except (OSError, RuntimeError) as exc:
        free = _free_mib(path.parent if path.parent.exists() else Path("."))
        space = f"; {free:.0f} MiB free there" if free is not None else ""
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc).splitlines()[0][:200]
        raise UserError(f"cannot write {what} {path}: {reason}{space}; free disk space or choose another "
                        f"folder (the previous file, if any, is unchanged)") from None


def write_artefact(path: str | Path, kind: str, meta: Mapping[str, Any], payload: Mapping[str, Any] | None = None,
                   format_version: int | None = None) -> None:
    """Write an artefact of `kind` to `path` atomically (`save_torch_atomic`); the folder is made if needed."""
    data = artefact_dict(kind, meta, payload, format_version)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    save_torch_atomic(data, path, kind.replace("-", " "))


def write_artefact_dict(path: str | Path, data: Mapping[str, Any]) -> None:
    """Write an artefact held as its dict (as read, or built by `artefact_dict`), after checking it is one."""
    art = artefact_from_dict(data, source=str(path))
    write_artefact(path, art.kind, art.meta, art.payload, art.format_version)


# ---- reading ------------------------------------------------------------------------------------
def _kinds(expected: str | Sequence[str] | None) -> tuple[str, ...]:
    if expected is None:
        return tuple(KINDS)
    names = (expected,) if isinstance(expected, str) else tuple(expected)
    for name in names:
        _kind(name)
    return names


def _describe(expected: tuple[str, ...]) -> str:
    return " or ".join(KINDS[k].description for k in expected)


def _a(words: str) -> str:
    """`words` with its indefinite article."""
    return ("an " if words[:1].lower() in "aeiou" or words.startswith("ONNX") else "a ") + words


def check_kind_and_version(kind: str, version: Any, expected: str | Sequence[str] | None, source: str,
                           written_by: str = "") -> int:
    """The one check every reader runs: the kind is one of `expected` and its format is not newer than
    this pifhands reads; returns the format version as an int."""
    wanted = _kinds(expected)
    if kind not in KINDS:
        raise UserError(f"{source} is a pifhands file of kind {kind!r}, unknown to this pifhands "
                        f"({_describe(wanted)} expected); it may have been written by a newer pifhands")
    if kind not in wanted:
        raise UserError(f"{source} is {_a(KINDS[kind].description)}, not {_a(_describe(wanted))}; {KINDS[kind].use}")
    if isinstance(version, bool):
        version = None
    try:
        number = int(version if version is not None else 1)
    except (TypeError, ValueError):
        raise UserError(f"{source}: malformed {KINDS[kind].description} (format_version {version!r})") from None
    current = KINDS[kind].version
    if number > current:
        by = f" ({written_by})" if written_by else ""
        raise UserError(f"{source} was written by a newer pifhands{by}: {KINDS[kind].description} format {number}, "
                        f"this pifhands ({__version__}) reads up to {current}; upgrade pifhands")
    return number


def _not_pifhands(source: str, wanted: tuple[str, ...]) -> UserError:
    hint = KINDS[wanted[0]].use if len(wanted) == 1 else "give a file pifhands wrote"
    return UserError(f"{source} is not a pifhands {_describe(wanted)} (it names no pifhands format); {hint}")


def _migrate(kind: str, data: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(meta, payload) of a PyTorch artefact's dict, older layouts included."""
    rest = {k: v for k, v in data.items() if k not in ENVELOPE_KEYS}
    if kind == "lifter" and "meta" not in data:  # format 1: `version`, the meta at the top level
        payload = {"state_dict": rest.pop("state_dict")} if "state_dict" in rest else {}
        rest.pop("version", None)
        return rest, payload
    meta = data.get("meta")
    return (dict(meta) if isinstance(meta, Mapping) else meta), rest


def artefact_from_dict(data: Any, expected: str | Sequence[str] | None = None, source: str = "the file") -> Artefact:
    """An artefact held as its dict (a file's contents, or an entry nested in another artefact)."""
    wanted = _kinds(expected)
    name = data.get("format") if isinstance(data, Mapping) else None
    if not isinstance(name, str) or not name.startswith(PREFIX):
        raise _not_pifhands(source, wanted)
    kind = name[len(PREFIX):]
    raw_version = data.get("format_version", data.get("version") if kind == "lifter" else None)
    written_by = data.get("pifhands_version")
    written_by = written_by if isinstance(written_by, str) else ""
    version = check_kind_and_version(kind, raw_version, wanted, source, f"pifhands {written_by}" if written_by else "")
    meta, payload = _migrate(kind, data)
    if not isinstance(meta, dict):
        raise UserError(f"{source}: malformed {KINDS[kind].description}: 'meta' is {type(meta).__name__}, "
                        f"not a mapping")
    return Artefact(kind, version, meta, payload, written_by, source)


def artefact_props(kind: str, meta: Mapping[str, Any], format_version: int | None = None) -> dict[str, str]:
    """An artefact's envelope and meta as string entries (an ONNX model's `metadata_props`): strings as
    they are, other values as JSON (their keys listed in `json_keys`)."""
    props = {"format": PREFIX + kind, "format_version": str(_version_to_write(kind, format_version)),
             "pifhands_version": __version__}
    as_json = []
    for key, value in meta.items():
        if key in ENVELOPE_KEYS or key == JSON_KEYS_PROP:
            raise ValueError(f"meta entry {key!r} takes the name of an envelope entry")
        if isinstance(value, str):
            props[str(key)] = value
        else:
            props[str(key)] = json.dumps(value)
            as_json.append(str(key))
    props[JSON_KEYS_PROP] = ",".join(sorted(as_json))
    return props


def artefact_from_props(props: Mapping[str, str], expected: str | Sequence[str] | None = None,
                        source: str = "the model") -> Artefact:
    """An artefact whose envelope and meta are string entries (`artefact_props`; ONNX `metadata_props`)."""
    wanted = _kinds(expected)
    name = props.get("format")
    if not isinstance(name, str) or not name.startswith(PREFIX):
        raise _not_pifhands(source, wanted)
    kind = name[len(PREFIX):]
    written_by = str(props.get("pifhands_version", ""))
    version = check_kind_and_version(kind, props.get("format_version"), wanted, source,
                                     f"pifhands {written_by}" if written_by else "")
    as_json = {k for k in str(props.get(JSON_KEYS_PROP, "")).split(",") if k}
    meta: dict[str, Any] = {}
    for key, value in props.items():
        if key in ENVELOPE_KEYS or key == JSON_KEYS_PROP:
            continue
        try:
            if key in as_json:
                meta[key] = json.loads(value)
            elif kind == "onnx" and key in _LEGACY_ONNX_TYPES:  # strings, as every ONNX model was written
                meta[key] = _LEGACY_ONNX_TYPES[key](value)
            else:
                meta[key] = value
        except (TypeError, ValueError):
            raise UserError(f"{source}: malformed {KINDS[kind].description}: metadata {key!r} is {value[:80]!r}") \
                from None
    return Artefact(kind, version, meta, {}, written_by, source)


def _read_onnx_props(model: str | Path | bytes, source: str) -> dict[str, str]:
    try:
        import onnx
    except ImportError:
        raise UserError("reading an ONNX model needs the onnx package: pip install 'pifhands[onnx]' "
                        "(or pip install onnx onnxruntime)") from None
    try:
        proto = onnx.load_from_string(model) if isinstance(model, bytes) else onnx.load(str(model))
    except Exception as exc:  # noqa: BLE001 - protobuf raises its own exception types
        raise UserError(f"cannot read ONNX model {source}: {type(exc).__name__}: "
                        f"{(str(exc).splitlines() or ['unreadable'])[0][:200]}") from None
    return {p.key: p.value for p in proto.metadata_props}


def load_torch(source: str | Path | bytes, what: str = "file") -> Any:
    """`torch.load(..., weights_only=True)` of a file or its bytes on the CPU; a damaged file, or one holding
    objects other than tensors and plain data, is a one-line UserError naming it."""
    name = "the data" if isinstance(source, bytes) else str(source)
    try:
        return torch.load(io.BytesIO(source) if isinstance(source, bytes) else Path(source),
                          map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many kinds for a file that is not its own
        if isinstance(exc, pickle.UnpicklingError):
            reason = "it holds objects other than tensors and plain data, or is damaged (refused unread)"
        else:
            lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
            reason = f"{type(exc).__name__}: {lines[0][:200] if lines else 'unreadable'}"
        raise UserError(f"cannot read {what} {name}: {reason}; give a file pifhands wrote") from None


def is_onnx(source: str | Path | bytes) -> bool:
    """Whether `source` is read as an ONNX model: a file named *.onnx, or bytes that are no zip archive
    (PyTorch files are)."""
    if isinstance(source, bytes):
        return not source.startswith(b"PK")
    return Path(source).suffix.lower() == ".onnx"


def read_artefact(source: str | Path | bytes, expected: str | Sequence[str] | None = None) -> Artefact:
    """Read the artefact in a file (PyTorch or ONNX) or its bytes; `expected` names the kinds the
    caller takes (None: any). Errors are one-line UserErrors naming the file and what to do."""
    wanted = _kinds(expected)
    name = "the data" if isinstance(source, bytes) else str(source)
    if not isinstance(source, bytes) and not Path(source).is_file():
        raise UserError(f"{_describe(wanted)} {name} does not exist")
    if is_onnx(source):
        return artefact_from_props(_read_onnx_props(source, name), wanted, name)
    data = load_torch(source, _describe(wanted))
    return artefact_from_dict(data, wanted, name)
