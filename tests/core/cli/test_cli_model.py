# SPDX-License-Identifier: GPL-3.0-or-later
"""The train / generate / info commands, run as a user would (subprocesses): results and bad input."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from machinedancing.core.motion import vmd_file
from machinedancing.core.model.generation import FORMAT_VERSION
from machinedancing.core.motion.skeleton import STANDARD

import choreography

ROOT = Path(__file__).resolve().parents[3]


def run(*args, cwd=None):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT / "addon")
    env.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".cache" / "numba"))
    return subprocess.run([sys.executable, "-m", "machinedancing", *map(str, args)], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=600)


def assert_clear_failure(proc, *words):
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.startswith("machinedancing: error:")]
    assert len(lines) == 1, proc.stderr
    for w in words:
        assert w in lines[0], lines[0]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    model = choreography.trained()[0]
    model.save(d / "model.npz")
    arr = choreography.arrangement(10, seed=5)
    y, sr, grid = choreography.song(arr, 126.0, seed=5)
    choreography.write_song_wav(d / "song.wav", y, sr)
    choreography.write_beats(d / "song.beats.txt", grid)
    choreography.write_song_wav(d / "silent.wav", np.zeros(10 * sr, dtype=np.float32), sr)
    choreography.write_song_wav(d / "short.wav", y[: int(1.5 * sr)], sr)
    (d / "text.mp3").write_text("not an mp3\n" * 50)
    (d / "one_bar.txt").write_text("0.5 bar\n0.98\n1.46\n1.94\n2.42 bar\n")
    (d / "backwards.txt").write_text("0.5 bar\n0.98\n0.9\n1.94\n2.42 bar\n")
    (d / "garbage.txt").write_text("0.5 bar\nlorem ipsum\n")
    (d / "microseconds.txt").write_text("".join(f"{i * 1e-6:.6f}{' bar' if i % 4 == 0 else ''}\n"
                                                for i in range(12)))
    for name, start in (("after_the_song.txt", 60.0), ("before_the_song.txt", -100.0), ("far_away.txt", 1e12)):
        (d / name).write_text("".join(f"{start + 0.5 * i:.4f}{' bar' if i % 4 == 0 else ''}\n" for i in range(60)))
    with np.load(d / "model.npz", allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    with open(d / "v99.npz", "wb") as f:
        np.savez(f, **dict(arrays, format_version=np.array(99)))
    with open(d / "tampered.npz", "wb") as f:
        np.savez(f, **dict(arrays, vocab_theta=arrays["vocab_theta"][:, :1]))
    return d, grid


def test_generate_writes_a_vmd_and_npz(files, tmp_path):
    d, grid = files
    out, npz = tmp_path / "dance.vmd", tmp_path / "dance.npz"
    proc = run("generate", d / "song.wav", "-m", d / "model.npz", "-o", out, "--npz", npz,
               "--beats", d / "song.beats.txt", "--variation", "0.5", "--seed", "3", "--every-frame")
    assert proc.returncode == 0, proc.stderr
    assert "[" in proc.stderr and "100%" in proc.stderr        # the progress bar
    assert "every frame" in proc.stdout
    motion = vmd_file.read_vmd(out)
    assert len(motion.bone_tracks()) == 24                       # the legs through 足ＩＫ / つま先ＩＫ, IK on
    assert all(motion.ik_enabled(c.ik_bone, np.array([0.0])).all() for c in STANDARD.ik_chains)
    assert "IK on" in proc.stdout
    fk = tmp_path / "fk.vmd"
    proc = run("generate", d / "song.wav", "-m", d / "model.npz", "-o", fk, "--beats", d / "song.beats.txt",
               "--every-frame", "--fk-legs", "-q")
    assert proc.returncode == 0 and "FK legs, IK off" in proc.stdout, proc.stderr
    fk_motion = vmd_file.read_vmd(fk)
    assert len(fk_motion.bone_tracks()) == 20
    assert not any(fk_motion.ik_enabled(c.ik_bone, np.array([0.0])).any() for c in STANDARD.ik_chains)
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o666 & ~umask          # not left private by the temp file
    with np.load(npz, allow_pickle=False) as z:
        np.testing.assert_allclose(motion.bone_tracks()["センター"].locations, z["pose"][:, :3], atol=1e-5)
        first = z["pose"].copy()
    again = tmp_path / "again.npz"
    assert run("generate", d / "song.wav", "-m", d / "model.npz", "-o", tmp_path / "again.vmd", "--npz", again,
               "--beats", d / "song.beats.txt", "--variation", "0.5", "--seed", "3", "-q",
               "--every-frame").returncode == 0
    with np.load(again, allow_pickle=False) as z:
        np.testing.assert_array_equal(z["pose"], first)             # same seed, same dance
    assert (tmp_path / "again.vmd").read_bytes() == out.read_bytes()


def test_generate_reduces_keys_by_default_within_the_tolerances(files, tmp_path):
    from machinedancing.core.motion import dance_keys, quat

    d, grid = files
    outputs = {}
    for label, extra in (("default", []), ("loose", ["--rotation-tolerance", "3", "--position-tolerance", "0.1"]),
                         ("dense", ["--every-frame"])):
        out, npz = tmp_path / f"{label}.vmd", tmp_path / f"{label}.npz"
        proc = run("generate", d / "song.wav", "-m", d / "model.npz", "-o", out, "--npz", npz,
                   "--beats", d / "song.beats.txt", "--variation", "0.5", "-q", "--fk-legs", *extra)
        assert proc.returncode == 0, proc.stderr
        assert "per bone per second" in proc.stdout
        with np.load(npz, allow_pickle=False) as z:
            pose = z["pose"].astype(float)
        outputs[label] = (out, vmd_file.read_vmd(out))
    T = pose.shape[0]
    sizes = {label: out.stat().st_size for label, (out, _) in outputs.items()}
    assert sizes["default"] < 0.25 * sizes["dense"] and sizes["loose"] < sizes["default"]
    for label, tol_deg, tol_pos in (("default", 1.0, 0.02), ("loose", 3.0, 0.1)):
        played = dance_keys.playback_pose(outputs[label][1].bone_tracks(), np.arange(T, dtype=float))
        assert np.linalg.norm(played[:, :3] - pose[:, :3], axis=-1).max() <= tol_pos + 1e-5
        for k in range(19):
            a, b = played[:, 3 + 4 * k:7 + 4 * k], pose[:, 3 + 4 * k:7 + 4 * k]
            assert np.degrees(quat.angle_between(a, b)).max() <= tol_deg + 1e-3


@pytest.mark.parametrize("args, words", [
    (["--rotation-tolerance", "-1"], ["--rotation-tolerance", "positive"]),
    (["--rotation-tolerance", "90"], ["--rotation-tolerance", "45"]),
    (["--position-tolerance", "0"], ["--position-tolerance", "positive"]),
])
def test_generate_bad_tolerances(files, tmp_path, args, words):
    d, _ = files
    out = tmp_path / "out.vmd"
    proc = run("generate", d / "song.wav", "-m", d / "model.npz", "-o", out, "--beats", d / "song.beats.txt",
               *args)
    assert_clear_failure(proc, *words)
    assert not out.exists()


def test_generate_with_bpm_and_downbeat(files, tmp_path):
    d, grid = files
    out = tmp_path / "bpm.vmd"
    proc = run("generate", d / "song.wav", "-m", d / "model.npz", "-o", out, "--bpm", "126",
               "--downbeat", f"{grid.times[0]:.4f}", "-q")
    assert proc.returncode == 0, proc.stderr
    assert "126.0 BPM" in proc.stdout


def test_info(files):
    d, _ = files
    proc = run("info", d / "model.npz")
    assert proc.returncode == 0, proc.stderr
    assert "K = 4" in proc.stdout and "Kz = 4" in proc.stdout and "synthetic test data" in proc.stdout
    proc = run("info", d / "model.npz", "--json")
    assert proc.returncode == 0 and f'"format_version": {FORMAT_VERSION}' in proc.stdout


@pytest.mark.parametrize("case, args, words", [
    ("silent audio", ["silent.wav"], ["silent"]),
    ("audio shorter than two bars", ["short.wav", "--bpm", "120", "--downbeat", "0.5"], ["shorter than two bars"]),
    ("non-audio file", ["text.mp3"], ["text.mp3"]),
    ("missing audio", ["absent.wav"], ["absent.wav"]),
    ("beats file with one bar", ["song.wav", "--beats", "one_bar.txt"], ["two bars"]),
    ("beats not increasing", ["song.wav", "--beats", "backwards.txt"], ["increase"]),
    ("garbage beats", ["song.wav", "--beats", "garbage.txt"], ["line 2"]),
    ("beats far too close", ["song.wav", "--beats", "microseconds.txt"], ["microseconds.txt", "in seconds"]),
    # issue 23: beats that do not touch the song were danced on a grid extrapolated into it
    ("beats after the song", ["song.wav", "--beats", "after_the_song.txt"], ["after_the_song.txt", "outside the song"]),
    ("beats before the song", ["song.wav", "--beats", "before_the_song.txt"], ["the beats run from -100 s"]),
    ("beats at 10^12 s", ["song.wav", "--beats", "far_away.txt"], ["1e+12 s", "give this song's beats", "or detect them"]),
    ("model of another version", ["song.wav", "-m", "v99.npz"], ["version 99", "retrain"]),
    ("model with tampered shapes", ["song.wav", "-m", "tampered.npz"], ["vocab_theta"]),
    ("not a model", ["song.wav", "-m", "garbage.txt"], ["not a readable model file"]),
    ("bpm without downbeat", ["song.wav", "--bpm", "120"], ["--downbeat"]),
    ("beat accent out of range", ["song.wav", "--beat-accent", "1.5"], ["beat accent", "from 0", "to 1"]),
])
def test_generate_bad_input(files, tmp_path, case, args, words):
    d, _ = files
    args = [str(d / a) if (d / a).exists() or a.endswith((".wav", ".txt", ".npz", ".mp3")) else a for a in args]
    if "-m" not in args:
        args += ["-m", str(d / "model.npz")]
    out = tmp_path / "out.vmd"
    proc = run("generate", *args, "-o", out)
    assert_clear_failure(proc, *words)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []                          # no temporary left behind


def test_generate_checks_both_outputs_before_writing_either(files, tmp_path):
    d, _ = files
    (tmp_path / "folder").mkdir()
    proc = run("generate", d / "song.wav", "-m", d / "model.npz", "-o", tmp_path / "dance.vmd",
               "--npz", tmp_path / "folder", "--beats", d / "song.beats.txt", "-q")
    assert_clear_failure(proc, "--npz", "is a directory")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder"]       # no VMD written either
    proc = run("generate", d / "song.wav", "-m", d / "model.npz", "-o", tmp_path / "folder",
               "--beats", d / "song.beats.txt", "-q")
    assert_clear_failure(proc, "-o", "is a directory")


def test_train_a_folder_without_usable_dance(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    proc = run("train", empty, "-o", tmp_path / "m.npz")
    assert_clear_failure(proc, "no .vmd")
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "dance.vmd").write_bytes(b"Vocaloid Motion Data 0002\0\0\0\0\0" + b"\x01" * 7)
    (broken / "dance.wav").write_bytes(b"RIFF")
    proc = run("train", broken, "-o", tmp_path / "m.npz")
    assert_clear_failure(proc, "no usable dance")
    assert not (tmp_path / "m.npz").exists()


def test_train_bad_manifest(tmp_path):
    (tmp_path / "m.toml").write_text('[[dance]]\nvmd = "nowhere.vmd"\n')
    proc = run("train", tmp_path / "m.toml", "-o", tmp_path / "m.npz")
    assert_clear_failure(proc, "nowhere.vmd", "not found")
    proc = run("train", tmp_path / "absent.toml", "-o", tmp_path / "m.npz")
    assert_clear_failure(proc, "absent.toml")
    assert not (tmp_path / "m.npz").exists()


BUNDLED = ROOT / "addon" / "machinedancing" / "models" / "default.npz"


@pytest.mark.skipif(not BUNDLED.is_file(), reason="the bundled model is not built yet (python build.py train)")
def test_the_bundled_model_is_used_without_m(files, tmp_path):
    d, _ = files
    proc = run("info")
    assert proc.returncode == 0, proc.stderr
    assert f"format version {FORMAT_VERSION}" in proc.stdout and "NON-COMMERCIAL" in proc.stdout
    out = tmp_path / "bundled.vmd"
    proc = run("generate", d / "song.wav", "-o", out, "-q")
    assert proc.returncode == 0, proc.stderr
    assert len(vmd_file.read_vmd(out).bone_tracks()) == 24


class _Terminal:
    """A stand-in for stderr on a terminal: records what is written."""

    def __init__(self):
        self.text = ""

    def isatty(self):
        return True

    def write(self, s):
        self.text += s

    def flush(self):
        pass


def test_progress_bar_stays_on_success_and_is_wiped_on_failure():
    from machinedancing.core.cli.model import ProgressBar

    ok = _Terminal()
    with ProgressBar("train", stream=ok) as bar:
        bar(0.5, "clustering")
        bar(1.0, "done")
    assert ok.text.endswith("\n") and "100%" in ok.text.rsplit("\r", 1)[-1]

    failed = _Terminal()
    with pytest.raises(RuntimeError):
        with ProgressBar("generate", stream=failed) as bar:
            bar(0.3, "beats")
            raise RuntimeError("bad song")
    last = failed.text.rsplit("\r", 2)
    assert failed.text.endswith("\r") and last[-2].strip() == ""   # the bar's line is blanked, no newline
    assert "\n" not in failed.text


def _generate(d, *args):
    return run("generate", d / "song.wav", "-m", d / "model.npz", "--beats", d / "song.beats.txt", "-q", *args)


def test_a_failure_writing_the_npz_leaves_the_old_vmd(files, tmp_path):
    """-o A --npz B commits both or neither: B under a parent that is a file fails, A stays as it was."""
    d, _ = files
    old = tmp_path / "dance.vmd"
    old.write_bytes(b"the old dance")
    (tmp_path / "plain").write_text("a file, not a folder")
    proc = _generate(d, "-o", old, "--npz", tmp_path / "plain" / "dance.npz")
    assert_clear_failure(proc, "dance.npz", "could not write")
    assert old.read_bytes() == b"the old dance"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dance.vmd", "plain"]


def test_a_full_disk_writing_the_npz_is_one_line_naming_it_and_leaves_the_old_vmd(files, tmp_path):
    import resource

    d, _ = files
    old = tmp_path / "dance.vmd"
    old.write_bytes(b"the old dance")
    env = dict(os.environ, PYTHONPATH=str(ROOT / "addon"))
    env.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".cache" / "numba"))
    limit = 180_000              # the VMD (161 kB) fits under it, the npz (203 kB) does not
    proc = subprocess.run([sys.executable, "-m", "machinedancing", "generate", str(d / "song.wav"), "-m",
                           str(d / "model.npz"), "--beats", str(d / "song.beats.txt"), "-q", "-o", str(old),
                           "--npz", str(tmp_path / "dance.npz")],
                          capture_output=True, text=True, env=env, timeout=600,
                          preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit)))
    assert_clear_failure(proc, "dance.npz", "could not write", "File too large")
    assert "ZipFile" not in proc.stderr and "Exception ignored" not in proc.stderr
    assert old.read_bytes() == b"the old dance"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dance.vmd"]


def test_outputs_keep_their_mode_follow_symlinks_and_write_into_devices(files, tmp_path):
    d, _ = files
    target = tmp_path / "real" / "dance.vmd"
    target.parent.mkdir()
    target.write_bytes(b"old")
    os.chmod(target, 0o600)
    link = tmp_path / "link.vmd"
    link.symlink_to(target)
    npz = tmp_path / "dance.npz"
    npz.write_bytes(b"old")
    os.chmod(npz, 0o640)
    proc = _generate(d, "-o", link, "--npz", npz)
    assert proc.returncode == 0, proc.stderr
    assert link.is_symlink() and os.readlink(link) == str(target)          # the link stays a link
    assert vmd_file.read_vmd(target).bones.shape[0] > 0                    # its target is the new dance
    assert oct(target.stat().st_mode & 0o777) == oct(0o600) and oct(npz.stat().st_mode & 0o777) == oct(0o640)
    null = tmp_path / "null"
    try:
        os.mknod(null, 0o666 | __import__("stat").S_IFCHR, os.makedev(1, 3))
    except PermissionError:
        pytest.skip("making a device node needs root")
    proc = _generate(d, "-o", null, "--npz", null)
    assert proc.returncode == 0, proc.stderr
    assert __import__("stat").S_ISCHR(null.stat().st_mode)                 # still a device, not a file
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dance.npz", "link.vmd", "null", "real"]


@pytest.mark.parametrize("delay", [0.0, 0.15, 0.4, 1.0, 2.5])
def test_ctrl_c_at_any_moment_is_one_line_and_exit_130(files, tmp_path, delay):
    import signal
    import time

    d, _ = files
    env = dict(os.environ, PYTHONPATH=str(ROOT / "addon"))
    env.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".cache" / "numba"))
    (tmp_path / "dance.vmd").write_bytes(b"old")
    proc = subprocess.Popen([sys.executable, "-m", "machinedancing", "generate", str(d / "song.wav"), "-m",
                             str(d / "model.npz"), "--beats", str(d / "song.beats.txt"), "-q", "-o",
                             str(tmp_path / "dance.vmd"), "--npz", str(tmp_path / "dance.npz")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=600)
    if proc.returncode == 0:                # finished before the signal: both new
        assert sorted(p.name for p in tmp_path.iterdir()) == ["dance.npz", "dance.vmd"]
        return
    # At 0 s the interpreter has not set its handlers: killed, silent (a shell says 130).  The ~20 ms of
    # Python's own start-up after that (importing runpy) are Python's, before any code of ours runs.
    if proc.returncode == -signal.SIGINT:
        assert err == "" and delay < 0.05, err
    else:
        assert proc.returncode == 130, (proc.returncode, err)
        assert err == "machinedancing: interrupted\n", err
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names in (["dance.vmd"], ["dance.npz", "dance.vmd"]), names        # no temporary left
    if names == ["dance.vmd"]:
        assert (tmp_path / "dance.vmd").read_bytes() == b"old"
