# SPDX-License-Identifier: GPL-3.0-or-later
"""Motion captures as training material: ``bvh = ...`` dances (``mocap_dir``, ``map``) in a manifest
or a folder, their windows (retargeted poses), grids given or estimated from the motion."""
import numpy as np
import pytest

import choreography
from bvh_builders import build_skeleton, capture_bvh
from machinedancing.core.music import beats, motion_beats
from machinedancing.core import manifest, pipeline
from machinedancing.core.model import training_data
from machinedancing.core.motion import quat
from machinedancing.core.model import windows
from machinedancing.core.motion.bvh_retarget import load_capture
from machinedancing.core.errors import TrainingDataError
from machinedancing.core.motion.skeleton import POSE_ROTATION_BONES, pose_rotation_slice

BPM = 140.0
BARS = 12


def _write_capture(path, pose, seed=0):
    text, _ = capture_bvh(build_skeleton("mmd", "A", seed=seed), pose)
    path.write_text(text, encoding="utf-8")


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """mmd/ (a VMD + its synthetic song + beats) and mocap/ (a capture of another synthetic dance)."""
    root = tmp_path_factory.mktemp("data")
    (root / "mmd").mkdir()
    (root / "mocap").mkdir()
    fns = choreography.motif_functions()
    arr = choreography.arrangement(BARS, seed=3)
    y, sr, grid = choreography.song(arr, BPM, seed=3)
    choreography.write_song_wav(root / "mmd" / "song.wav", y, sr)
    choreography.write_beats(root / "mmd" / "song.beats.txt", grid)
    choreography.write_dance_vmd(root / "mmd" / "song.vmd", fns, arr, grid, offset_frames=0.0,
                                 num_frames=int(len(y) / sr * 30))
    capture_grid = beats.BeatGrid.from_bpm(BPM, 0.5, BARS * 4 * 60 / BPM + 1.0)
    frames = np.arange(int((BARS * 4 * 60 / BPM + 0.5) * 30))
    pose = choreography.dance_poses(fns, choreography.arrangement(BARS, seed=4), capture_grid, frames / 30.0)
    _write_capture(root / "mocap" / "take.bvh", pose)
    return root, capture_grid, pose


def _manifest(root, text):
    path = root / "m.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_manifest_reads_bvh_dances_from_mocap_dir(data):
    root, _, _ = data
    (root / "names.map.toml").write_text('[bones]\nlower_body = "下半身"\n', encoding="utf-8")
    m = manifest.read_manifest(_manifest(root, """
data_dir = "mmd"
mocap_dir = "mocap"
[[dance]]
vmd = "song.vmd"
audio = "song.wav"
[[dance]]
bvh = "take.bvh"
map = "names.map.toml"
bpm = 140.0
downbeat_frame = 15.0
"""))
    song, take = m.dances
    assert m.mocap_dir == root / "mocap" and song.motion_file == root / "mmd" / "song.vmd" and song.bvh is None
    assert take.vmd is None and take.bvh == root / "mocap" / "take.bvh" and take.motion_file == take.bvh
    assert take.name == "take" and take.joint_map == root / "names.map.toml" and take.grid_source == "bpm"
    # without mocap_dir, bvh files are looked for in data_dir
    m = manifest.read_manifest(_manifest(root, 'data_dir = "mocap"\n[[dance]]\nbvh = "take.bvh"\n'))
    assert m.mocap_dir == root / "mocap" and m.dances[0].grid_source == "estimated from motion"


@pytest.mark.parametrize("body, words", [
    ('[[dance]]\nvmd = "song.vmd"\nbvh = "take.bvh"\n', "either vmd"),
    ('[[dance]]\nname = "x"\n', "the motion file is missing"),
    ('[[dance]]\nvmd = "song.vmd"\nmap = "m.toml"\n', "map (a joint map) is for a bvh dance"),
    ('[[dance]]\nbvh = "missing.bvh"\n', "bvh: file not found"),
    ('[[dance]]\nbvh = "take.bvh"\nmap = "missing.toml"\n', "map: file not found"),
])
def test_manifest_bvh_mistakes_name_the_field(data, body, words):
    root, _, _ = data
    with pytest.raises(TrainingDataError, match=words.replace("(", r"\(").replace(")", r"\)")):
        manifest.read_manifest(_manifest(root, 'data_dir = "mmd"\nmocap_dir = "mocap"\n' + body))
    with pytest.raises(TrainingDataError, match="motion capture folder not found"):
        manifest.read_manifest(_manifest(root, 'data_dir = "mmd"\nmocap_dir = "nowhere"\n'
                                               '[[dance]]\nvmd = "song.vmd"\n'))


def test_a_folder_of_dances_includes_its_captures(data):
    root, _, _ = data
    m = manifest.load_training_set(root / "mocap")
    assert [(d.name, d.vmd, d.bvh) for d in m.dances] == [("take", None, root / "mocap" / "take.bvh")]


def test_bvh_windows_are_the_retargeted_poses_on_the_grid(data):
    root, grid, pose = data
    spec = manifest.read_manifest(_manifest(root, 'data_dir = "mocap"\n[[dance]]\nbvh = "take.bvh"\n'
                                                  'bpm = 140.0\ndownbeat_frame = 15.0\n')).dances[0]
    d = training_data.dance_windows(spec)
    assert d.info["grid"] == "bpm" and d.bars.size >= BARS - 2
    times = windows.window_times(d.grid, d.bars)                      # (N, S) seconds of the capture
    capture = load_capture(spec.bvh)
    np.testing.assert_allclose(d.pose_windows, capture.poses_at(times.reshape(-1)).reshape(d.pose_windows.shape),
                               atol=1e-9)
    np.testing.assert_allclose(d.pose_at(times[0]), d.pose_windows[0], atol=1e-9)
    # the standard hierarchy converts exactly: the windows are the dance the capture was made from
    # (between its frames, the joints' rotations interpolated as the reader does)
    x = np.clip(times.reshape(-1) * 30.0, 0.0, pose.shape[0] - 1.0)      # the capture holds its ends
    i0 = np.minimum(np.floor(x).astype(int), pose.shape[0] - 2)
    w = x - i0
    got = d.pose_windows.reshape(-1, 79)
    for k in range(len(POSE_ROTATION_BONES)):
        cols = pose_rotation_slice(k)
        expected = quat.nlerp(pose[i0, cols], pose[i0 + 1, cols], w)
        # 1e-3°: the builder's Euler angles lose digits near gimbal lock
        assert np.degrees(quat.angle_between(got[:, cols], expected)).max() < 1e-3, POSE_ROTATION_BONES[k]


def _hits_on_beats(bpm: float, seconds: float, seed: int = 0) -> np.ndarray:
    """(T, 79) poses at 30 fps moving from one random pose to the next each beat, still on the beats."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * 30)) / 30.0
    beat = t * bpm / 60.0
    k, u = np.floor(beat).astype(int), beat - np.floor(beat)
    ease = u * u * (3 - 2 * u)
    n = k.max() + 2
    axes = rng.normal(size=(19, 3))
    angles = rng.uniform(-0.6, 0.6, size=(n, 19))
    pose = np.zeros((t.size, 79))
    offsets = rng.uniform(-0.5, 0.5, size=(n, 3))
    pose[:, :3] = offsets[k] + ease[:, None] * (offsets[k + 1] - offsets[k])
    ang = angles[k] + ease[:, None] * (angles[k + 1] - angles[k])
    for b in range(19):
        pose[:, pose_rotation_slice(b)] = quat.from_axis_angle(np.broadcast_to(axes[b], (t.size, 3)), ang[:, b])
    return pose


@pytest.mark.parametrize("bpm", [118.0, 172.0, 210.0])
def test_a_captures_grid_is_estimated_from_its_motion(tmp_path, bpm):
    """Stillness on the beats (hits) at 118, 172 and 210 BPM: the grid estimated from the retargeted
    motion has that tempo and puts its beats on the hits (up to 240 BPM for captures)."""
    _write_capture(tmp_path / "hits.bvh", _hits_on_beats(bpm, 30.0, seed=int(bpm)))
    spec = manifest.load_training_set(tmp_path).dances[0]
    d = training_data.dance_windows(spec)
    assert d.info["grid"] == "estimated from motion"
    assert d.info["tempo_bpm"] == pytest.approx(bpm, abs=0.3)
    beat_times = d.grid.times[(d.grid.times > 1.0) & (d.grid.times < 29.0)]
    phase = (beat_times * bpm / 60.0) % 1.0
    assert np.all(np.minimum(phase, 1 - phase) < 0.08)                 # on the hits, within 0.08 beat
    assert motion_beats.CAPTURE_MAX_BPM >= 220


def test_train_from_a_song_dance_and_a_capture(data):
    root, _, _ = data
    path = _manifest(root, """
data_dir = "mmd"
mocap_dir = "mocap"
[[dance]]
vmd = "song.vmd"
audio = "song.wav"
beats_file = "mmd/song.beats.txt"
[[dance]]
name = "capture"
bvh = "take.bvh"
bpm = 140.0
downbeat_frame = 15.0
""")
    model, summary = pipeline.train(path, n_vocab=3, n_music=2)
    by_name = {d["name"]: d for d in summary["dances"]}
    assert set(by_name) == {"song", "capture"}
    assert by_name["capture"]["windows"] >= BARS - 2 and by_name["capture"]["grid"] == "bpm"
    assert summary["music_windows"] < summary["windows"]              # the capture has no music
    assert summary["n_vocab_requested"] == 3 and model.n_vocab >= 3     # hard EM's K, then energy splits
