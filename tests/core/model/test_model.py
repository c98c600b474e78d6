# SPDX-License-Identifier: GPL-3.0-or-later
"""The model: standardisation, generation, the model file and its checks."""
import io
import json
import zipfile

import numpy as np
import pytest

from machinedancing.core.music import audio
from machinedancing.core.model import generation, gp, model_file, standardization, windows
from machinedancing.core.motion import quat
from machinedancing.core.errors import ModelFileError
from machinedancing.core.motion.skeleton import POSE_ROTATION_BONES, pose_rotation_slice

import choreography

ROT = [pose_rotation_slice(k) for k in range(len(POSE_ROTATION_BONES))]


@pytest.fixture(scope="module")
def trained():
    return choreography.trained()


@pytest.fixture(scope="module")
def new_song():
    arr = choreography.arrangement(12, seed=50)
    y, sr, grid = choreography.song(arr, 128.0, seed=50)
    return audio.compute_features(y, sr), grid, len(y) / sr, arr


@pytest.fixture(scope="module")
def saved(trained, tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "m.npz"
    trained[0].save(path)
    return path


# ----------------------------------------------------------------------------- standardisation

def test_quaternion_alignment_is_sign_free_and_continuous():
    rng = np.random.default_rng(0)
    w = rng.normal(size=(6, 48, 79))
    base = quat.normalize(rng.normal(size=(19, 4)))
    for k, cols in enumerate(ROT):   # smooth tracks near a per-bone base rotation, random signs per sample
        ang = np.linspace(0, 1.0, 48)[None, :] * rng.uniform(0.2, 1, (6, 1))
        q = quat.multiply(base[k], quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), ang))
        w[:, :, cols] = q * rng.choice([-1.0, 1.0], size=(6, 48, 1))
    ref = standardization.quaternion_reference(w)
    aligned = standardization.align_pose_windows(w, ref)
    flipped = w.copy()
    for cols in ROT:
        flipped[:, :, cols] *= -1
    np.testing.assert_allclose(standardization.align_pose_windows(flipped, ref), aligned, atol=1e-12)
    for k, cols in enumerate(ROT):
        q = aligned[:, :, cols]
        assert np.all(np.sum(q[:, 1:] * q[:, :-1], axis=-1) > 0)       # continuous along each window
        assert np.all(np.sum(q * ref[k], axis=-1) > 0)                  # one hemisphere across windows
    np.testing.assert_allclose(aligned[:, :, :3], w[:, :, :3])


def test_alignment_keeps_a_turn_through_180_degrees_continuous():
    ang = np.linspace(0.0, 2 * np.pi, 48)           # a full spin within one window
    w = np.zeros((1, 48, 79))
    for cols in ROT:
        w[0, :, cols] = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), ang)
    aligned = standardization.align_pose_windows(w, standardization.quaternion_reference(w))
    q = aligned[0][:, ROT[0]]
    assert np.all(np.sum(q[1:] * q[:-1], axis=-1) > 0.99)


def test_standardizer_round_trip_and_floor():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(100, 5)) * [1, 2, 3, 0, 1e-6]
    st = standardization.Standardizer.fit(x, 0.01)
    np.testing.assert_allclose(st.inverse(st.transform(x)), x, atol=1e-12)
    assert st.std[3] == 0.01 and st.std[4] == 0.01
    z = st.transform(x)
    np.testing.assert_allclose(z[:, :3].std(axis=0), 1.0)
    blocks = standardization.Standardizer.fit_blocks(x[:, :3], [slice(0, 3)], 1e-3)
    np.testing.assert_allclose(blocks.std, np.sqrt(np.mean(x[:, :3].std(axis=0) ** 2)))


def test_model_stores_standardised_statistics_of_aligned_windows(trained):
    model = trained[0]
    # every vocabulary's mean window is standardised: de-standardised it is a pose near unit quaternions
    pose = model.pose_standardizer.inverse(model.vocab.mean_window)
    norms = np.stack([np.linalg.norm(pose[..., cols], axis=-1) for cols in ROT])
    assert norms.min() > 0.8     # aligned signs: averaging did not cancel quaternions out
    assert model.n_vocab == choreography.N_MOTIFS and model.n_music == choreography.N_MOTIFS


# ----------------------------------------------------------------------------- generation

def test_generation_is_deterministic_and_seeded(trained, new_song):
    model = trained[0]
    feats, grid, duration, _ = new_song
    a = model.generate(feats, grid, duration, seed=1)
    b = model.generate(feats, grid, duration, seed=2)
    np.testing.assert_array_equal(a.pose, b.pose)                    # variation 0: the mean, seed unused
    c = model.generate(feats, grid, duration, seed=3, variation=1.0)
    d = model.generate(feats, grid, duration, seed=3, variation=1.0)
    e = model.generate(feats, grid, duration, seed=4, variation=1.0)
    np.testing.assert_array_equal(c.pose, d.pose)
    assert np.abs(c.pose - e.pose).max() > 1e-2
    assert np.abs(c.pose - a.pose).max() > 1e-2
    np.testing.assert_array_equal(a.vocab, c.vocab)                  # variation changes motion, not choice


def test_generated_dance_shape_times_and_unit_quaternions(trained, new_song):
    model = trained[0]
    feats, grid, duration, _ = new_song
    dance = model.generate(feats, grid, duration, fps=24.0, variation=0.5, seed=0)
    T = int(np.floor(duration * 24.0)) + 1
    assert dance.pose.shape == (T, 79) and dance.pose.dtype == np.float32
    np.testing.assert_allclose(dance.times, np.arange(T) / 24.0)
    for cols in ROT:
        np.testing.assert_allclose(np.linalg.norm(dance.pose[:, cols], axis=1), 1.0, atol=1e-5)
    assert np.all(np.diff(dance.bars) == 1)
    assert dance.bars.shape == dance.vocab.shape
    # the windows cover the whole song
    p0, p1 = grid.time_to_position(0.0), grid.time_to_position(duration)
    assert dance.bars[0] - 0.5 <= p0 and dance.bars[-1] + 1.0 >= p1


def _steps(pose):
    rot = np.max([quat.angle_between(pose[1:, c], pose[:-1, c]) for c in ROT], axis=0)
    return rot + np.linalg.norm(np.diff(pose[:, :3], axis=0), axis=1)


def test_generated_dance_is_continuous_across_window_joins(trained, new_song):
    model = trained[0]
    feats, grid, duration, _ = new_song
    for variation in (0.0, 1.0):
        dance = model.generate(feats, grid, duration, variation=variation, seed=5)
        pose = dance.pose.astype(float)
        steps = _steps(pose)
        pos = grid.time_to_position(dance.times)
        frac = pos - np.floor(pos)
        joins = ((frac[:-1] < 0.5) & (frac[1:] >= 0.5)) | (np.floor(pos[1:]) > np.floor(pos[:-1]))
        assert joins.sum() >= 10
        assert steps[joins].max() <= 1.5 * steps[~joins].max()


def test_generation_follows_the_music(trained, new_song):
    model, truth, _ = trained
    feats, grid, duration, arr = new_song
    mapping = choreography.vocab_to_motif(np.concatenate(model.training_labels.vocab), truth)
    dance = model.generate(feats, grid, duration)
    inside = (dance.bars >= 0) & (dance.bars < arr.size)
    chosen = np.array([mapping[int(v)] for v in dance.vocab[inside]])
    assert np.mean(chosen == arr[dance.bars[inside]]) >= 0.9


def test_window_motion_is_the_vocabulary_mean(trained):
    model = trained[0]
    t = np.linspace(-0.5, 1.0, 20)
    for v in range(model.n_vocab):
        pose = model.window_poses(v, t)
        z = model.vocab.posteriors(model.grid_t)[v].mean(t)
        raw = model.pose_standardizer.inverse(z)
        np.testing.assert_allclose(pose[:, :3], raw[:, :3])
        for cols in ROT:
            np.testing.assert_allclose(pose[:, cols], raw[:, cols] / np.linalg.norm(raw[:, cols], axis=1,
                                                                                   keepdims=True))


def test_song_bars_cover_the_song(new_song):
    _, grid, duration, _ = new_song
    bars = generation.song_bars(grid, duration)
    assert grid.time_to_position(0.0) >= bars[0] - 0.5
    assert grid.time_to_position(duration) < bars[-1] + 1.0
    assert grid.time_to_position(duration) >= bars[-1] - 0.5   # the last window is not beyond the song


# ----------------------------------------------------------------------------- the model file

def test_save_load_round_trip(trained, saved, new_song):
    model = trained[0]
    loaded = model_file.load_model(saved)
    assert loaded.n_vocab == model.n_vocab and loaded.n_music == model.n_music
    np.testing.assert_array_equal(loaded.counts.transition, model.counts.transition)
    np.testing.assert_allclose(loaded.vocab.mean_window, model.vocab.mean_window, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(loaded.tables.log_transition, model.tables.log_transition)
    assert loaded.metadata["format_version"] == generation.FORMAT_VERSION
    assert loaded.metadata["data_terms"] == "synthetic test data"
    assert loaded.metadata["n_vocab"] == model.n_vocab
    assert loaded.metadata["features"]["sample_rate"] == audio.SAMPLE_RATE
    feats, grid, duration, _ = new_song
    a = model.generate(feats, grid, duration, variation=0.7, seed=9)
    b = loaded.generate(feats, grid, duration, variation=0.7, seed=9)
    np.testing.assert_array_equal(a.vocab, b.vocab)
    np.testing.assert_allclose(a.pose, b.pose, atol=1e-3)
    text = loaded.describe()
    assert "K = 4" in text and "synthetic test data" in text
    with np.load(saved, allow_pickle=False) as npz:        # plain arrays only
        assert set(npz.files) == set(generation.ARRAY_SPEC)
        assert npz["vocab_mean_window"].dtype == np.float32


def _rewrite(src, dst, change):
    with np.load(src, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    change(arrays)
    with open(dst, "wb") as f:
        np.savez(f, **arrays)
    return dst


def _set(key, value):
    def change(arrays):
        arrays[key] = value(arrays[key]) if callable(value) else value
    return change


@pytest.mark.parametrize("change, words", [
    (_set("format_version", np.array(99)), "version 99"),
    (_set("vocab_mean_window", lambda a: a[:, :40]), "vocab_mean_window"),
    (_set("transition_counts", lambda a: a[:-1]), "transition_counts"),
    (_set("music_mean_window", lambda a: a[..., :16]), "music_mean_window"),
    (_set("pose_std", lambda a: -a), "pose_std"),
    (_set("vocab_theta", lambda a: np.full_like(a, np.nan)), "non-finite"),
    (_set("vocab_count", lambda a: a.astype(float)), "dtype"),
    (_set("pose_bones", lambda a: a[::-1]), "pose layout"),
    (_set("grid_t", lambda a: a * 0.5), "grid"),
    (_set("metadata_json", np.array("{not json")), "JSON"),
    (lambda arrays: arrays.pop("smoothing"), "'smoothing' is missing"),
    (_set("format", np.array("something-else")), "not a MachineDancing model"),
    (_set("vocab_theta", lambda a: a + 800.0), "outside the bounds"),          # would give NaN poses
    (_set("music_theta", lambda a: a - 800.0), "outside the bounds"),
    (_set("vocab_mean_window", lambda a: np.full_like(a, 3e38)), "implausibly large"),
    (_set("vocab_generated", lambda a: a + 5), "vocab_generated"),
    (_set("speed_target", np.array([1.5, -1.0])), "speed target"),
    # issue 23: damaged numbers that were danced (a dancer standing still; one vocabulary for the song)
    (_set("pose_std", lambda a: np.full_like(a, 1e-300)), "pose_std holds spreads below the floor"),
    (_set("music_std", lambda a: np.full_like(a, 1e-300)), "music_std holds spreads below the floor"),
    (_set("quat_reference", lambda a: np.zeros_like(a)), "unit quaternions"),
    (_set("quat_reference", lambda a: a * 3.0), "unit quaternions"),
    (_set("transition_counts", lambda a: np.zeros_like(a)), "transition_counts are all zero"),
    (_set("cooccurrence_counts", lambda a: np.zeros_like(a)), "cooccurrence_counts are all zero"),
])
def test_tampered_model_files_are_refused_clearly(saved, tmp_path, change, words):
    bad = _rewrite(saved, tmp_path / "bad.npz", change)
    with pytest.raises(ModelFileError) as err:
        model_file.load_model(bad)
    msg = str(err.value)
    assert words in msg and "\n" not in msg and str(bad) in msg


def test_a_model_trained_under_the_earlier_noise_bound_still_loads(saved, tmp_path):
    """Format 2 first bounded σ² at 0.01; such files load and generate as they were trained."""
    def loose(arrays):
        arrays["vocab_theta"][:, 0] = np.log(gp.NOISE_VAR_MAX_FORMAT_2)
        arrays["music_theta"][:, 0] = np.log(gp.NOISE_VAR_MAX_FORMAT_2)
    assert gp.NOISE_VAR_MAX < gp.NOISE_VAR_MAX_FORMAT_2
    m = model_file.load_model(_rewrite(saved, tmp_path / "loose.npz", loose))
    assert np.allclose(np.exp(m.vocab.theta[:, 0]), gp.NOISE_VAR_MAX_FORMAT_2)
    def beyond(arrays):
        arrays["vocab_theta"][:, 0] = np.log(gp.NOISE_VAR_MAX_FORMAT_2) + 0.5
    above = _rewrite(saved, tmp_path / "above.npz", beyond)
    with pytest.raises(ModelFileError, match="outside the bounds"):
        model_file.load_model(above)


def _first_format(arrays):
    """The arrays as format version 1 wrote them: θ = (log σ², log λ), no speed prior, no
    generation flags."""
    arrays["format_version"] = np.array(1)
    for name in ("vocab_theta", "music_theta"):
        arrays[name] = arrays[name][:, :2]
    arrays.pop("speed_target")
    arrays.pop("vocab_generated")
    arrays.pop("vocab_spread")


def test_a_model_of_the_previous_format_is_refused_in_one_line(saved, tmp_path):
    old = _rewrite(saved, tmp_path / "old.npz", _first_format)
    with pytest.raises(ModelFileError) as err:
        model_file.load_model(old)
    msg = str(err.value)
    assert "\n" not in msg and str(old) in msg and "version 1" in msg
    assert "retrain" in msg and "bundled model" in msg


def test_non_model_files_are_refused(saved, tmp_path):
    cases = {"garbage.npz": b"this is not a zip file at all",
             "truncated.npz": saved.read_bytes()[:2000],
             "empty.npz": b""}
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(ModelFileError):
            model_file.load_model(tmp_path / name)
    with pytest.raises(ModelFileError, match="no such model"):
        model_file.load_model(tmp_path / "absent.npz")
    pickled = tmp_path / "pickled.npz"
    with open(pickled, "wb") as f:
        np.savez(f, format=np.array("machinedancing-model"), evil=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ModelFileError, match="objects"):
        model_file.load_model(pickled)


def _member_data_span(data: bytes, name: str) -> tuple[int, int]:
    """(start, end) of a zip member's compressed bytes in ``data``."""
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        info = zf.getinfo(name)
    header = info.header_offset
    name_len, extra_len = int.from_bytes(data[header + 26:header + 28], "little"), \
        int.from_bytes(data[header + 28:header + 30], "little")
    start = header + 30 + name_len + extra_len
    return start, start + info.compress_size


def test_flipped_bytes_in_compressed_data_are_refused_in_one_line(saved, tmp_path):
    """zlib.error (inflating the damaged bytes fails before the CRC is checked) was a traceback."""
    data = saved.read_bytes()
    start, end = _member_data_span(data, "vocab_mean_window.npy")
    bad = bytearray(data)
    for k in range(start + 2, start + 12):
        bad[k] ^= 0xFF
    (tmp_path / "flipped.npz").write_bytes(bytes(bad))
    with pytest.raises(ModelFileError, match=r"not a readable model file") as err:
        model_file.load_model(tmp_path / "flipped.npz")
    assert "\n" not in str(err.value)


def test_fifty_damaged_models_load_or_are_refused_in_one_line(saved, tmp_path):
    """Bytes flipped inside the members' data, the directory or the headers: a ModelFileError or a model."""
    data = saved.read_bytes()
    with zipfile.ZipFile(saved) as zf:
        names = zf.namelist()
    rng = np.random.default_rng(23)
    outcomes = {"refused": 0, "loaded": 0}
    for k in range(50):
        bad = bytearray(data)
        if k % 3 == 0:
            lo, hi = 0, len(data)
        else:
            lo, hi = _member_data_span(data, names[int(rng.integers(len(names)))])
        for i in rng.integers(lo, max(lo + 1, hi), int(rng.integers(1, 8))):
            bad[int(i)] ^= int(rng.integers(1, 256))
        path = tmp_path / f"damaged{k}.npz"
        path.write_bytes(bytes(bad))
        try:
            model_file.load_model(path)
        except ModelFileError as exc:
            assert "\n" not in str(exc) and str(path) in str(exc)
            outcomes["refused"] += 1
        else:
            outcomes["loaded"] += 1
    assert outcomes["refused"] >= 40, outcomes


def test_a_header_claiming_a_huge_array_is_refused_before_allocating(saved, tmp_path):
    bad = tmp_path / "huge.npz"
    with zipfile.ZipFile(saved) as src, zipfile.ZipFile(bad, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "vocab_mean_window.npy":
                head = data[:128].decode("latin1")
                old = head[head.index("'shape': (") + 10:head.index(")", head.index("'shape': ("))]
                new = "9999999, 48, 79"
                data = data.replace(old.encode("latin1"), new.encode("latin1").ljust(len(old))[:len(old)]
                                    if len(new) <= len(old) else new.encode("latin1"), 1)
                if len(new) > len(old):   # keep the header length: pad by trimming spaces
                    hdr_end = data.index(b"\n") + 1
                    header = data[:hdr_end]
                    excess = len(new) - len(old)
                    header = header[:hdr_end - 1 - excess] + b"\n"
                    data = header + data[hdr_end:]
            dst.writestr(info, data)
    with pytest.raises(ModelFileError, match="claims shape"):
        model_file.load_model(bad)


def test_save_is_atomic(trained, saved, tmp_path, monkeypatch):
    target = tmp_path / "model.npz"
    target.write_bytes(saved.read_bytes())
    before = target.read_bytes()

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")
    monkeypatch.setattr(np.lib.format, "write_array", boom)
    with pytest.raises(RuntimeError):
        trained[0].save(target)
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.npz"]


def test_metadata_is_json_with_training_summary(saved):
    with np.load(saved, allow_pickle=False) as npz:
        meta = json.loads(str(npz["metadata_json"]))
    tr = meta["training"]
    assert [d["name"] for d in tr["dances"]] == ["synthetic0", "synthetic1"]
    assert tr["windows"] == sum(d["windows"] for d in tr["dances"])
    assert meta["window"]["grid_size"] == windows.GRID_T.size
    assert set(meta["smoothing"]) == {"initial", "transition", "music_given_vocab"}


def test_held_out_evaluation_sees_the_structure():
    from machinedancing.core import pipeline

    dances, _ = choreography.training_dances()
    figures = pipeline.held_out_evaluation(dances, folds=2, n_vocab=4, n_music=4)
    assert figures["held_out_windows"] == sum(d.pose_windows.shape[0] for d in dances)
    # (the mixture density of held-out windows is not above an independent Gaussian any
    # more: the noise bound makes the vocabularies sure of their moves, and a held-out bar
    # danced 1/16 bar off is far from them; the music still picks the right vocabulary)
    assert np.isfinite(figures["mixture_per_element"])
    # the music picks the right motif: the chosen vocabulary beats most others on the held-out
    # window's density (0.93 at σ² ≤ 0.01; 0.87 at σ² ≤ 0.003 and at σ² = 0.001, where a bar danced 1/16 bar off
    # is farther, in units of σ², from its motif's vocabulary)
    assert figures["viterbi_rank"] >= 0.85
    assert figures["viterbi_per_element"] > figures["music_blind_per_element"] + 0.3
    assert figures["oracle_per_element"] >= figures["viterbi_per_element"]


def test_a_vocabulary_whose_members_turn_a_bone_opposite_ways_is_not_generated():
    """Two members spinning 下半身 left and right average to a quaternion near zero, which normalised
    jumps by up to 160° between samples: such a vocabulary is not generated (``fitting.rotations_agree``)."""
    from types import SimpleNamespace

    from machinedancing.core.model import fitting

    t = np.linspace(-0.5, 1.0, 48)
    k = POSE_ROTATION_BONES.index("下半身")

    def window(turn_degrees):
        pose = np.zeros((t.size, 79))
        pose[:, 6::4] = 1.0                                              # every bone at rest (w = 1)
        angle = np.radians(turn_degrees) * (t + 0.5) / 1.5
        pose[:, pose_rotation_slice(k)] = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), angle)
        return pose

    class Mean:
        def __init__(self, pose):
            self.pose = pose

        def mean(self, _t):
            return self.pose

    spin = 0.5 * (window(170.0) + window(-170.0))                        # the two members' mean
    still = window(30.0)
    model = SimpleNamespace(grid_t=t, n_vocab=2, pose_standardizer=SimpleNamespace(inverse=lambda z: z),
                            vocab=SimpleNamespace(posteriors=lambda _t: [Mean(spin), Mean(still)]))
    np.testing.assert_array_equal(fitting.rotations_agree(model), [False, True])
