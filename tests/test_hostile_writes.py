"""Faults while writing: a full disk mid-write, kill -9, two writers, the umask, stale temp files."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from pifhands._util.atomic import remove_stale_temps, write_atomic, write_json_atomic, write_text_atomic


@pytest.mark.parametrize("umask,expected", [(0o022, 0o644), (0o027, 0o640), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_write_mode_follows_umask(tmp_path, umask, expected):
    old = os.umask(umask)
    try:
        write_text_atomic(tmp_path / "a.txt", "x")
    finally:
        os.umask(old)
    assert (os.stat(tmp_path / "a.txt").st_mode & 0o777) == expected


@pytest.mark.parametrize("writer", ["text", "bytes", "json"])
def test_disk_full_mid_write_keeps_previous_file(tmp_path, writer):
    """The write raises OSError 28 after writing part of the data: old content kept, no temp file."""
    target = tmp_path / "out.json"
    write_text_atomic(target, '{"old": 1}')

    class FullDisk:
        def __init__(self, f):
            self.f, self.n = f, 0

        def write(self, data):
            self.n += 1
            if self.n > 1:
                raise OSError(28, "No space left on device")
            return self.f.write(data[: max(1, len(data) // 2)])

    def failing(f):
        w = FullDisk(f)
        payload = {"text": "y" * 100, "bytes": b"z" * 100, "json": "w" * 100}[writer]
        w.write(payload)
        w.write(payload)

    with pytest.raises(OSError) as info:
        write_atomic(target, failing, mode="wb" if writer == "bytes" else "w")
    assert info.value.errno == 28
    assert json.loads(target.read_text()) == {"old": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]


def test_target_that_is_a_folder_is_refused(tmp_path):
    (tmp_path / "d").mkdir()
    with pytest.raises(IsADirectoryError, match="is a folder"):
        write_text_atomic(tmp_path / "d", "x")
    assert list((tmp_path / "d").iterdir()) == []


def test_stale_temp_files_of_dead_writers_are_removed(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(dead.stdout)
    stale = tmp_path / f".a.json.{dead_pid}.abc123.tmp"
    alive = tmp_path / f".a.json.{os.getppid()}.def456.tmp"  # a running process (our parent)
    other = tmp_path / f".b.json.{dead_pid}.xyz.tmp"  # another target's: not ours to touch
    for p in (stale, alive, other):
        p.write_text("partial")
    write_json_atomic(tmp_path / "a.json", {"k": 1})
    assert not stale.exists() and alive.exists() and other.exists()
    assert remove_stale_temps(tmp_path / "b.json") == 1 and not other.exists()


_SLOW_WRITER = r"""
import sys, time
from pifhands._util.atomic import write_atomic
target = sys.argv[1]
def slow(f):
    f.write('{"part": "')
    f.flush()
    print("writing", flush=True)
    time.sleep(30)
    f.write('done"}')
write_atomic(target, slow)
"""


def test_kill_9_mid_write_leaves_old_file_and_next_write_cleans_up(tmp_path):
    target = tmp_path / "pred.json"
    write_text_atomic(target, '{"old": true}')
    proc = subprocess.Popen([sys.executable, "-c", _SLOW_WRITER, str(target)], stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})
    try:
        assert proc.stdout.readline().strip() == "writing"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert json.loads(target.read_text()) == {"old": True}
    assert len(list(tmp_path.glob(".pred.json.*.tmp"))) == 1  # the killed writer's leftover
    write_text_atomic(target, '{"new": true}')
    assert json.loads(target.read_text()) == {"new": True}
    assert [p.name for p in tmp_path.iterdir()] == ["pred.json"]


_WRITER = r"""
import sys
from pifhands._util.atomic import write_json_atomic
folder, tag = sys.argv[1], sys.argv[2]
for i in range(150):
    write_json_atomic(f"{folder}/shared_{i % 5}.json", {"writer": tag, "i": i, "pad": "x" * 20000})
    write_json_atomic(f"{folder}/{tag}_{i % 3}.json", {"writer": tag, "i": i})
"""


def test_two_processes_writing_one_folder(tmp_path):
    """Two writers into one folder: every file is whole JSON from one writer, none lost, no temp file left."""
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    procs = [subprocess.Popen([sys.executable, "-c", _WRITER, str(tmp_path), tag], env=env) for tag in ("A", "B")]
    assert [p.wait(300) for p in procs] == [0, 0]
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted([f"shared_{i}.json" for i in range(5)] + [f"{t}_{i}.json" for t in "AB" for i in range(3)])
    for p in tmp_path.iterdir():
        data = json.loads(p.read_text())
        assert data["writer"] in ("A", "B")


@pytest.mark.parametrize("damage", ["cut in half", "zero-filled tail", "emptied", "old marker, cut"])
def test_damaged_synthetic_cache_is_rendered_again(tmp_path, damage):
    """Point 15: an annotation file of a finished cache cut off later made every train fail with
    JSONDecodeError and was never rebuilt; now the set counts as incomplete and is rendered again."""
    from pifhands.synthetic import writer
    from pifhands.training import records

    config = {"model": "hand", "dataset": "synthetic",
              "data": {"cache_dir": str(tmp_path / "cache"), "synthetic_preset": "bench", "synthetic_seed": None}}
    first = records.synthetic_records(config, "val", 2, workers=1, progress=False)
    folder = records.synthetic_cache(config, "val", 2)
    target = folder / "annotations" / "hand.json"
    whole = target.read_bytes()
    if damage == "cut in half":
        target.write_bytes(whole[: len(whole) // 2])
    elif damage == "zero-filled tail":
        target.write_bytes(whole[:-100] + b"\x00" * 100)
    elif damage == "emptied":
        target.write_bytes(b"")
    else:  # a marker written before sizes were recorded
        info = json.loads((folder / writer.INFO_FILE).read_text())
        info.pop("annotation_bytes")
        (folder / writer.INFO_FILE).write_text(json.dumps(info))
        target.write_bytes(whole[:-7])
    assert not writer.is_complete(folder, 2, preset="bench", split="val")
    again = records.synthetic_records(config, "val", 2, workers=1, progress=False)
    assert target.read_bytes() == whole
    assert [(p, len(s.annotations)) for p, s in again] == [(p, len(s.annotations)) for p, s in first]


def test_plot_that_fails_mid_write_keeps_previous_png(tmp_path):
    """Plots are written atomically: a savefig that dies half-way leaves the old PNG and no temp file."""
    from pifhands.viz.figure import new_figure, save_figure

    target = tmp_path / "loss.png"
    fig = new_figure(2, 2)
    fig.add_subplot().plot([0, 1], [1, 0])
    save_figure(fig, target)
    before = target.read_bytes()
    assert before.startswith(b"\x89PNG")

    class Boom:
        def savefig(self, f, format):
            f.write(b"\x89PNG half")
            raise OSError(28, "No space left on device")

        def tight_layout(self):
            pass

    with pytest.raises(OSError):
        save_figure(Boom(), target)
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["loss.png"]

