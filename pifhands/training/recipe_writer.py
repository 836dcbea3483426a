"""Write decoder thresholds into a recipe file, changing no other byte of it.

    >>> set_recipe_decoder('{"model": "hand"}', "mpii", {"seed_threshold": 0.1})
    '{"model": "hand", "decoder": {"mpii": {"seed_threshold": 0.1}}}'

A small reader of the JSON text finds the members of the recipe's objects with their offsets, so
that an edit replaces or inserts exactly one value; the result is parsed back and compared with
the intended recipe before anything is written.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

from pifhands._util.atomic import write_text_atomic

_WS = " \t\r\n"


def _skip_ws(text: str, i: int) -> int:
    while text[i] in _WS:
        i += 1
    return i


def _members(text: str, start: int) -> tuple[list[tuple[str, int, int, int]], int]:
    """Members of the JSON object whose '{' is at `start`: (key, key start, value start, value end),
    and the index of its closing '}'."""
    decoder = json.JSONDecoder()
    if text[start] != "{":
        raise ValueError(f"no JSON object at offset {start}")
    i = start + 1
    out = []
    while True:
        i = _skip_ws(text, i)
        if text[i] == "}":
            return out, i
        if text[i] == ",":
            i += 1
            continue
        key_start = i
        key, i = decoder.raw_decode(text, i)
        i = _skip_ws(text, i)
        if text[i] != ":":
            raise ValueError(f"expected ':' at offset {i}")
        value_start = _skip_ws(text, i + 1)
        _, i = decoder.raw_decode(text, value_start)
        out.append((key, key_start, value_start, i))


def _indent_of(text: str, pos: int) -> str:
    line_start = text.rfind("\n", 0, pos) + 1
    head = text[line_start:pos]
    return head if head.strip() == "" else ""


def _insert_member(text: str, obj_start: int, key: str, value: Any) -> str:
    members, close = _members(text, obj_start)
    entry = f"{json.dumps(key)}: {json.dumps(value)}"
    if members:
        _, key_start, _, value_end = members[-1]
        indent = _indent_of(text, key_start)
        sep = f",\n{indent}" if indent else ", "
        return text[:value_end] + sep + entry + text[value_end:]
    indent = _indent_of(text, obj_start) + "  "
    return text[:obj_start + 1] + f"\n{indent}{entry}\n{_indent_of(text, obj_start)}" + text[close:]


def _edited(text: str, dataset: str, settings: Mapping[str, Any]) -> str:
    """The text with `decoder.<dataset>` updated or inserted."""
    start = text.index("{")
    top, _ = _members(text, start)
    dec = next((m for m in top if m[0] == "decoder"), None)
    if dec is None:
        return _insert_member(text, start, "decoder", {dataset: dict(settings)})
    inner, _ = _members(text, dec[2])
    entry = next((m for m in inner if m[0] == dataset), None)
    if entry is None:
        return _insert_member(text, dec[2], dataset, dict(settings))
    value = dict(json.loads(text[entry[2]:entry[3]]))
    value.update(settings)
    return text[:entry[2]] + json.dumps(value) + text[entry[3]:]


def set_recipe_decoder(text: str, dataset: str, settings: Mapping[str, Any]) -> str:
    """Recipe JSON text with `decoder.<dataset>` updated by `settings`; every other byte unchanged.

    An existing `decoder.<dataset>` entry keeps its other keys; a missing one (or a missing
    `decoder` section) is added after the last entry of its object.
    """
    before = json.loads(text)
    new = _edited(text, dataset, settings)
    expected = json.loads(json.dumps(before))
    expected.setdefault("decoder", {}).setdefault(dataset, {}).update(json.loads(json.dumps(dict(settings))))
    if json.loads(new) != expected:  # never write a recipe that says something else
        raise RuntimeError("recipe edit went wrong; the recipe was not changed")
    return new


def write_recipe_decoder(path: str | Path, dataset: str, settings: Mapping[str, Any]) -> Path:
    """Update `decoder.<dataset>` of the recipe file at `path` atomically (see `set_recipe_decoder`)."""
    path = Path(path)
    text = path.read_text() if path.is_file() else "{}\n"
    write_text_atomic(path, set_recipe_decoder(text, dataset, settings))
    return path


def check_recipe_file(path: str | Path, flag: str = "--recipe-file") -> Path:
    """A UserError unless `path` is a recipe that may be edited (or does not exist yet): a JSON object with
    `model` or `train` and no key a recipe does not have (`_comment`-style keys aside), so that no other
    JSON file (a COCO annotation file, predictions, statistics) gains a `decoder` section."""
    from pifhands.errors import UserError
    from pifhands.training.recipe import default_config

    path = Path(path)
    if not path.exists():
        return path
    if not path.is_file():
        raise UserError(f"{flag} {path} is not a file; name a recipe (configs/<model>.json)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise UserError(f"{flag} {path} is not a readable JSON recipe ({exc})") from None
    known = set(default_config())
    foreign = sorted(k for k in data if not str(k).startswith("_") and k not in known) if isinstance(data, dict) else []
    if not isinstance(data, dict) or foreign or not ({"model", "train"} & set(data)):
        what = (f"it has keys a recipe does not have ({', '.join(map(str, foreign[:5]))})" if foreign
                else "it is not a JSON object with `model` or `train`")
        raise UserError(f"{flag} {path} is not a recipe: {what}; name a recipe (configs/<model>.json)")
    return path
