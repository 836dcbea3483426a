"""CMU Panoptic hand database `hand143_panopticdb/hands_v143_14817.json`.

Layout: {"root": [{img_paths: "imgs/00000001.jpg", img_width, img_height, objpos: [x, y] (hand
centre), joint_self: 21 x [x, y, flag] (flag 1 = labelled)}, ...]}, beside the `imgs/` folder.
Every entry is one RIGHT hand; entries naming the same image are merged into one sample (the
shipped file has one hand per image; our synthetic writer names one image per scene). Only the
right hand is annotated: for `hand-body-nzl` only right-hand types are known. Coordinates are
0-based pixels as shipped; file_name (img_paths) is relative to the folder holding the JSON.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any


from pifhands.errors import UserError
from pifhands.datasets.records import (N_HAND, Coverage, RawHand, RawImage, RawPerson, as_points,
                                       fill_sizes, read_json_file, resolve_image_root)
from pifhands.datasets.formats import register_format

RIGHT_ONLY = Coverage(right_hand=True)


@register_format("panoptic-v143", ("panoptic",), "CMU Panoptic hands_v143_14817.json (right hands)")
def read_hands_v143(path: Path, image_root: Path | str | None = None, data: dict[str, Any] | None = None,
                    split: str | None = None) -> list[RawImage]:
    """Read a hands_v143 file; `split` 'train' / 'val' filters on isValidation where present."""
    path = Path(path)
    data = read_json_file(path) if data is None else data
    entries = data.get("root") if isinstance(data, dict) else None
    if not isinstance(entries, list):
        raise UserError(f"{path}: a hands_v143 file has a 'root' list")
    by_image: dict[str, list[tuple[int, dict[str, Any]]]] = {}
    for k, e in enumerate(entries):
        if split is not None and "isValidation" in e and bool(e["isValidation"]) != (split == "val"):
            continue
        by_image.setdefault(str(e["img_paths"]), []).append((k, e))
    root = resolve_image_root([path.parent], list(by_image)[:8], image_root)
    images = []
    for name, members in by_image.items():
        persons = []
        for k, e in members:
            extra: dict[str, Any] = {"entry": k}
            if e.get("objpos") is not None:
                extra["objpos"] = [float(v) for v in e["objpos"]]
            hand = RawHand(as_points(e["joint_self"], N_HAND, "label"), side="right", extra=dict(extra))
            persons.append(RawPerson(hands=[hand], extra=extra))
        first = members[0][1]
        images.append(RawImage(file_name=name, width=int(first.get("img_width", 0)),
                               height=int(first.get("img_height", 0)), persons=persons, coverage=RIGHT_ONLY,
                               image_id=len(images) + 1, image_root=str(root),
                               extra={"hands_annotated": "right"}))
    fill_sizes(images)
    return images
