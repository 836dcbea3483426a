"""Hostile and odd image files: each is read as 8-bit RGB or refused with a one-line ImageReadError;
folders with symlink loops and FIFOs are searched without hanging."""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from pifhands._util.image_io import MAX_PIXELS, ImageReadError, read_image

RNG = np.random.default_rng(0)
RGB = RNG.integers(0, 255, (40, 50, 3), dtype=np.uint8)


def _jpeg(d: Path) -> bytes:
    Image.fromarray(RGB).save(d / "_src.jpg", quality=90)
    return (d / "_src.jpg").read_bytes()


def _write(d: Path, name: str) -> Path:
    """Write the hostile file `name` into `d`; its path."""
    p = d / name
    if name == "truncated.jpg":
        data = _jpeg(d)
        p.write_bytes(data[: len(data) // 2])
    elif name == "zero.jpg":
        p.write_bytes(b"")
    elif name == "text.png":
        p.write_text("not an image\n")
    elif name == "header_only.png":
        p.write_bytes(b"\x89PNG\r\n\x1a\n")
    elif name == "garbage_body.jpg":
        p.write_bytes(_jpeg(d)[:200] + os.urandom(3000))
    elif name == "huge_10000.png":
        Image.new("1", (10000, 10000)).save(p)  # 100 megapixels, a small file
    elif name == "cmyk.jpg":
        Image.fromarray(RGB).convert("CMYK").save(p)
    elif name == "animated.gif":
        frames = [Image.fromarray(np.full((20, 30, 3), v, np.uint8)) for v in (10, 200, 90)]
        frames[0].save(p, save_all=True, append_images=frames[1:], duration=50, loop=0)
    elif name == "rotated.jpg":
        img = Image.fromarray(RGB)
        exif = img.getexif()
        exif[0x0112] = 6
        img.save(p, exif=exif)
    elif name == "bad_exif.jpg":
        img = Image.fromarray(RGB)
        exif = img.getexif()
        exif[0x0112] = 77  # no such orientation
        img.save(p, exif=exif)
    elif name == "deep16.png":
        Image.fromarray(RNG.integers(0, 65535, (30, 20)).astype(np.uint16)).save(p)
    elif name == "one_pixel.png":
        Image.fromarray(RGB[:1, :1]).save(p)
    elif name == "float.tif":
        Image.fromarray(RNG.random((12, 9)).astype(np.float32) * 4000.0, "F").save(p)
    elif name == "palette_alpha.png":
        Image.fromarray(RGB).convert("P").save(p, transparency=0)
    elif name == "la.png":
        Image.fromarray(np.dstack([RGB[:, :, 0], RGB[:, :, 1]]), "LA").save(p)
    elif name == "png_named.jpg":
        Image.fromarray(RGB).save(p, format="PNG")
    elif name == "folder.jpg":
        p.mkdir()
    elif name == "fifo.jpg":
        os.mkfifo(p)
    else:
        raise KeyError(name)
    return p


#: file -> expected (H, W) when readable, None when it must be refused
CASES = {"truncated.jpg": None, "zero.jpg": None, "text.png": None, "header_only.png": None,
         "garbage_body.jpg": None, "huge_10000.png": None, "folder.jpg": None, "fifo.jpg": None,
         "cmyk.jpg": (40, 50), "animated.gif": (20, 30), "rotated.jpg": (50, 40), "bad_exif.jpg": (40, 50),
         "deep16.png": (30, 20), "one_pixel.png": (1, 1), "float.tif": (12, 9), "palette_alpha.png": (40, 50),
         "la.png": (40, 50), "png_named.jpg": (40, 50)}


@pytest.mark.parametrize("name", sorted(CASES))
def test_hostile_image_is_read_or_refused_in_one_line(tmp_path, name):
    path = _write(tmp_path, name)
    start = time.process_time()
    if CASES[name] is None:
        with pytest.raises(ImageReadError) as info:
            read_image(path)
        assert str(path) in str(info.value) and "\n" not in str(info.value)
    else:
        im = read_image(path)
        assert im.dtype == np.uint8 and im.shape == CASES[name] + (3,)
    assert time.process_time() - start < 2.0


def test_huge_image_is_refused_before_decoding(tmp_path):
    path = _write(tmp_path, "huge_10000.png")
    with pytest.raises(ImageReadError, match="above the limit"):
        read_image(path)
    assert 10000 * 10000 > MAX_PIXELS


def test_odd_images_keep_their_content(tmp_path):
    gif = read_image(_write(tmp_path, "animated.gif"))
    assert abs(int(gif.mean()) - 10) <= 2  # the first frame
    deep = read_image(_write(tmp_path, "deep16.png"))
    assert deep.max() > 200
    cmyk = read_image(_write(tmp_path, "cmyk.jpg")).astype(int)
    assert np.abs(cmyk - RGB).mean() < 40  # colours survive the CMYK round trip


def test_folder_with_symlink_loop_fifo_and_broken_link(tmp_path):
    from pifhands.cli.predict import collect_inputs

    root = tmp_path / "in"
    (root / "sub").mkdir(parents=True)
    Image.fromarray(RGB).save(root / "sub" / "a.jpg")
    Image.fromarray(RGB).save(root / "b.png")
    os.symlink(root, root / "sub" / "loop")  # a folder that contains itself
    os.symlink(root / "sub" / "a.jpg", root / "alias.jpg")  # the same file twice
    os.symlink(tmp_path / "nowhere.jpg", root / "broken.jpg")
    os.mkfifo(root / "pipe.jpg")
    start = time.process_time()
    paths, problems = collect_inputs([str(root), str(root / "pipe.jpg")])
    assert time.process_time() - start < 2.0
    assert sorted(p.resolve().name for p in paths) == ["a.jpg", "b.png"]  # the alias is the same file
    reasons = {p.name: r for p, r in problems}
    assert "loop" in reasons and "symlink loop" in reasons["loop"]
    assert "broken symlink" in reasons["broken.jpg"] and "regular file" in reasons["pipe.jpg"]
