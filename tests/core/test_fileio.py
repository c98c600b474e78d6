# SPDX-License-Identifier: GPL-3.0-or-later
import json
import os
import stat
import subprocess
import sys
import threading

import numpy as np
import pytest

from machinedancing.core import fileio
from machinedancing.core.errors import UserInputError
from machinedancing.core.fileio import atomic_output, write_bytes_atomic


def test_success_renames_into_place_with_normal_permissions(tmp_path):
    target = tmp_path / "sub" / "out.vmd"
    write_bytes_atomic(target, b"abc")
    assert target.read_bytes() == b"abc"
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~mask
    assert [p.name for p in target.parent.iterdir()] == ["out.vmd"]


def test_failure_leaves_existing_file_untouched_and_no_temp(tmp_path):
    target = tmp_path / "model.npz"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with atomic_output(target) as tmp:
            assert tmp.suffix == ".npz" and tmp.parent == tmp_path
            tmp.write_bytes(b"half")
            raise RuntimeError("writer failed")
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["model.npz"]


def test_a_directory_as_output_is_a_clear_error_and_writes_nothing(tmp_path):
    target = tmp_path / "out"
    target.mkdir()
    with pytest.raises(UserInputError, match="is a directory") as info:
        write_bytes_atomic(target, b"abc")
    assert str(target) in str(info.value) and "\n" not in str(info.value)
    assert [p.name for p in tmp_path.iterdir()] == ["out"] and list(target.iterdir()) == []


# ---- issue 23: one writer for every output

def test_a_replaced_file_keeps_its_mode(tmp_path):
    target = tmp_path / "dance.vmd"
    target.write_bytes(b"old")
    os.chmod(target, 0o600)
    write_bytes_atomic(target, b"new")
    assert target.read_bytes() == b"new" and stat.S_IMODE(target.stat().st_mode) == 0o600


def test_a_symlinked_output_updates_the_links_target(tmp_path):
    real = tmp_path / "real" / "dance.vmd"
    real.parent.mkdir()
    real.write_bytes(b"old")
    link = tmp_path / "link.vmd"
    link.symlink_to(real)
    write_bytes_atomic(link, b"new")
    assert link.is_symlink() and real.read_bytes() == b"new"
    dangling = tmp_path / "dangling.vmd"
    dangling.symlink_to(tmp_path / "real" / "new.vmd")
    write_bytes_atomic(dangling, b"made")                    # the link's target is created
    assert dangling.is_symlink() and (tmp_path / "real" / "new.vmd").read_bytes() == b"made"
    assert sorted(p.name for p in real.parent.iterdir()) == ["dance.vmd", "new.vmd"]


def test_a_device_node_is_written_into_and_stays_a_device(tmp_path):
    node = tmp_path / "null"
    try:
        os.mknod(node, 0o666 | stat.S_IFCHR, os.makedev(1, 3))          # a /dev/null of our own
    except PermissionError:
        pytest.skip("making a device node needs root (the FIFO test covers the rest)")
    write_bytes_atomic(node, b"x" * 100_000)
    fileio.savez_atomic(node, {"a": np.arange(10)})
    assert stat.S_ISCHR(node.stat().st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["null"]


def test_a_fifo_is_written_into_not_replaced(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    write_bytes_atomic(fifo, b"through the pipe")
    reader.join(10)
    assert got == [b"through the pipe"] and stat.S_ISFIFO(fifo.stat().st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe"]


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_leftover_temporaries_of_killed_runs_are_removed_and_commits_finished(tmp_path):
    dead = _dead_pid()
    stale = tmp_path / f".dance.vmd~md{dead}-0123abcd.vmd"           # a run killed before its rename
    stale.write_bytes(b"half")
    alive = tmp_path / f".dance.vmd~md{os.getppid()}-0123abcd.vmd"   # a run still writing: kept
    alive.write_bytes(b"busy")
    # a run killed between the renames of -o A --npz B: its record says what remained
    new_b = tmp_path / f".b.npz~md{dead}-89abcdef.npz"
    new_b.write_bytes(b"new B")
    (tmp_path / "b.npz").write_bytes(b"old B")
    (tmp_path / "a.vmd").write_bytes(b"new A")
    record = tmp_path / f".a.vmd~md{dead}-deadbeef.commit"
    record.write_text(json.dumps([[str(tmp_path / f".a.vmd~md{dead}-00000000.vmd"), str(tmp_path / "a.vmd")],
                                  [str(new_b), str(tmp_path / "b.npz")]]))
    user_file = tmp_path / ".notes~mdfoo"                            # not our pattern: left alone
    user_file.write_text("mine")
    write_bytes_atomic(tmp_path / "other.vmd", b"x")
    assert (tmp_path / "b.npz").read_bytes() == b"new B" and (tmp_path / "a.vmd").read_bytes() == b"new A"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [".notes~mdfoo", alive.name, "a.vmd", "b.npz", "other.vmd"])


def test_all_or_none_keeps_the_first_file_when_the_second_fails(tmp_path):
    a, b = tmp_path / "a.vmd", tmp_path / "b.npz"
    a.write_bytes(b"old A")
    with pytest.raises(RuntimeError):
        with fileio.all_or_none():
            write_bytes_atomic(a, b"new A")
            assert a.read_bytes() == b"old A"                  # the rename waits for the block's end
            with atomic_output(b) as tmp:
                tmp.write_bytes(b"half")
                raise RuntimeError("disk full")
    assert a.read_bytes() == b"old A" and sorted(p.name for p in tmp_path.iterdir()) == ["a.vmd"]
    (tmp_path / "plain").write_text("a file")
    with pytest.raises(UserInputError, match=r"b\.npz: could not write it") as info:
        with fileio.all_or_none():
            write_bytes_atomic(a, b"new A")
            write_bytes_atomic(tmp_path / "plain" / "b.npz", b"new B")      # a parent that is a file
    assert "\n" not in str(info.value) and a.read_bytes() == b"old A"
    with fileio.all_or_none():
        write_bytes_atomic(a, b"new A")
        write_bytes_atomic(b, b"new B")
    assert a.read_bytes() == b"new A" and b.read_bytes() == b"new B"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.vmd", "b.npz", "plain"]


def test_npz_bytes_read_back_as_numpy_writes_them(tmp_path):
    arrays = {"pose": np.arange(12, dtype=np.float32).reshape(3, 4), "names": np.array(["センター", "上半身"]),
              "fps": np.float64(30.0)}
    for compress in (False, True):
        path = tmp_path / f"x{compress}.npz"
        fileio.savez_atomic(path, arrays, compress=compress)
        with np.load(path, allow_pickle=False) as npz:
            assert set(npz.files) == set(arrays)
            for k, v in arrays.items():
                np.testing.assert_array_equal(npz[k], v)
