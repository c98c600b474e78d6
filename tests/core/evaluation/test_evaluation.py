# SPDX-License-Identifier: GPL-3.0-or-later
"""The evaluation protocol and its report, on a small synthetic set of dances (fast)."""
import json

import numpy as np
import pytest

from machinedancing.core.evaluation import metrics, protocol
from machinedancing.core.evaluation import folds as eval_folds, methods as eval_methods, report as eval_report
from machinedancing.core.motion import quat
from machinedancing.core.music.beats import BeatGrid
from machinedancing.core.motion.skeleton import POSE_DIM, POSE_ROTATION_BONES, pose_rotation_slice
from machinedancing.core.model.windows import GRID_T, window_times


def synthetic_pose(grid, phase):
    """``times -> (K, 79)``: a smooth dance in bar time whose movement differs with ``phase``.

    Everything is a function of a warped bar time whose speed is zero on every
    beat, so the whole body stops on the beats (speed minima exactly there).
    """
    def pose_at(times):
        q = np.asarray(grid.time_to_position(np.asarray(times, dtype=float)), dtype=float)
        p = q - np.sin(2 * np.pi * 4 * q) / (2 * np.pi * 4)
        pose = np.zeros((p.size, POSE_DIM))
        pose[:, 0] = 1.5 * np.sin(2 * np.pi * (p / 4 + phase))
        pose[:, 1] = -0.3 * np.sin(2 * np.pi * p / 3)
        pose[:, 2] = 0.5 * np.cos(2 * np.pi * p / 8)
        for k in range(len(POSE_ROTATION_BONES)):
            axis = np.array([np.cos(k + phase), np.sin(k), 0.5])
            ang = (0.5 * np.sin(2 * np.pi * (p + 0.1 * k + phase)) + 0.2 * np.sin(2 * np.pi * 2 * p + k)
                   + 0.3 * np.sin(2 * np.pi * p / np.sqrt(7.0) + k))  # not periodic in bars
            pose[:, pose_rotation_slice(k)] = quat.from_axis_angle(np.broadcast_to(axis, (p.size, 3)), ang)
        return pose
    return pose_at


def synthetic_dance(name, bpm, bars, phase, music=False, seed=0):
    grid = BeatGrid.from_bpm(bpm, 0.5, (bars + 3) * 4 * 60 / bpm)
    b = np.arange(1, bars + 1)
    pose_at = synthetic_pose(grid, phase)
    wt = window_times(grid, b)
    windows = pose_at(wt.reshape(-1)).reshape(wt.shape + (POSE_DIM,))
    mw = None
    if music:
        rng = np.random.default_rng(seed)
        mw = rng.normal(size=(b.size, GRID_T.size, eval_folds.MUSIC_DIM))
    return eval_folds.EvalDance(name=name, grid=grid, bars=b, pose_at=pose_at, pose_windows=windows,
                                music_windows=mw, info={"grid": "bpm", "tempo_bpm": bpm})


class StandInModel:
    """A stand-in with the model's generation interface: K mean windows, chosen round-robin."""

    def __init__(self, train, seed, k=3):
        windows = np.concatenate([d.pose_windows for d in train])
        labels = (np.arange(windows.shape[0]) + seed) % k
        self.means = []
        for v in range(k):
            w = windows[labels == v].copy()
            for j in range(len(POSE_ROTATION_BONES)):
                cols = pose_rotation_slice(j)
                w[:, :, cols] = quat.align_to(w[:, :, cols], w[:1, :, cols])
            self.means.append(w.mean(axis=0))
        self.n_vocab = k

    def choose_vocabularies(self, music, inside, bar_seconds=None):
        return np.arange(music.shape[0]) % self.n_vocab

    def window_poses(self, vocab, t, *, variation=0.0, rng=None):
        m = self.means[vocab]
        out = np.stack([np.interp(t, GRID_T, m[:, c]) for c in range(POSE_DIM)], axis=1)
        if variation > 0:
            out = out + variation * 0.01 * rng.normal(size=out.shape)
        for j in range(len(POSE_ROTATION_BONES)):
            cols = pose_rotation_slice(j)
            out[:, cols] = quat.normalize(out[:, cols])
        return out


def stand_in_trainer(train, *, seed, n_vocab, n_music):
    return eval_folds.TrainedModel(model=StandInModel(train, seed), music_free=False, seconds=0.0)


@pytest.fixture(scope="module")
def dances():
    return [synthetic_dance("song", 128.0, 18, 0.0, music=True, seed=1),
            synthetic_dance("b", 140.0, 10, 0.37),
            synthetic_dance("c", 118.0, 10, 0.71)]


def test_folds_leave_each_dance_out_and_split_the_song_by_time(dances):
    folds = eval_folds.make_folds(dances)
    assert [f.kind for f in folds] == ["leave-one-out"] * 3 + ["time split"]
    for f, d in zip(folds[:3], dances):
        assert f.target is d and d not in f.train and len(f.train) == 2
    split = folds[3]
    train_bars, test_bars = split.train[0].bars, split.target.bars
    assert test_bars.size == 18 - int(np.floor(2 / 3 * 18))
    # no training window [b - 0.5, b + 1) reaches into a test window
    assert train_bars.max() + 1.0 <= test_bars.min() - 0.5
    assert split.train[0].music_windows.shape[0] == train_bars.size
    assert split.target.pose_windows.shape[0] == test_bars.size


def test_window_samples_are_the_shared_grid_in_every_bar(dances):
    d = dances[1]
    times, index = protocol._window_sample_layout(d)
    assert index.shape == (d.bars.size, GRID_T.size)
    np.testing.assert_allclose(times[index], window_times(d.grid, d.bars), atol=1e-9)
    assert np.all(np.diff(times) > 0)
    ft = protocol.frame_times_of(d, 30.0)
    pos = d.grid.time_to_position(ft)
    assert pos[0] >= d.bars[0] - 0.5 - 1e-9 and pos[-1] < d.bars[-1] + 1.0


def test_report_on_a_synthetic_set(dances, tmp_path):
    result = protocol.evaluate(dances, seeds=2, variation=0.5, train_model=stand_in_trainer)
    assert len(result.folds) == 4
    for fold in result.folds:
        methods = fold["methods"]
        for key in ("model", "model_sampled", "cut_and_paste", "real", "training_real"):
            assert key in methods, (fold["name"], key)
        for key in ("model", "model_sampled", "cut_and_paste"):
            assert len(methods[key]["runs"]) == 2
            for run in methods[key]["runs"]:
                for metric, _, _ in protocol.METRIC_COLUMNS:
                    assert np.isfinite(run[metric]), (fold["name"], key, metric)
        # pasted windows are copies of training windows; the held-out dance is not
        cp = methods["cut_and_paste"]["runs"][0]
        assert cp["novelty"] < 1e-6 and cp["copies"] == 1.0
        assert methods["real"]["runs"][0]["novelty"] > 0.1
        # different seeds draw different windows; the posterior-mean model of the stand-in does not change
        assert methods["cut_and_paste"]["seed_diversity"] > 0
    split = result.folds[3]
    assert "retrieval" in split["methods"] and "retrieval" not in result.folds[1]["methods"]
    # the real dance dips on every beat of its own grid
    assert split["methods"]["real"]["runs"][0]["ba_bailando"] > 0.9

    report = eval_report.write_report(result, tmp_path, command="test")
    text = report.read_text(encoding="utf-8")
    assert "## Targets" in text and "## Summary over folds" in text
    for fold in result.folds:
        assert f"### {fold['name']}" in text
    table_rows = [ln for ln in text.splitlines() if ln.startswith("| model (posterior mean) |")]
    assert len(table_rows) == 1 + len(result.folds)  # the summary and every fold
    for row in table_rows:
        cells = [c.strip() for c in row.strip("|").split("|")[1:]]
        numbers = [float(c.split(" ± ")[0]) for c in cells if c not in ("—", "")]
        assert len(numbers) >= len(protocol.METRIC_COLUMNS) and all(np.isfinite(numbers))
    for name in ("vocabulary_timeline.png", "speed_vs_beats.png", "filmstrip.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
        assert f"]({name})" in text
    saved = json.loads((tmp_path / "results.json").read_text(encoding="utf-8"))
    assert len(saved["folds"]) == 4 and saved["settings"]["seeds"] == 2
    targets = protocol.check_targets(result)
    assert len(targets) == 6 and all(isinstance(t["holds"], bool) for t in targets)
    songs = {"rows": [{"song": "x", "speed_ratio": 1.0, "beat_ratio": 2.0, "copies": 0.0},
                      {"song": "synthesised_100bpm", "speed_ratio": 0.5, "beat_ratio": 1.0, "copies": 0.1}]}
    with_songs = {t["target"].split(":")[0]: t["holds"] for t in protocol.check_targets(result, songs)}
    assert with_songs["moves on every song"] is False            # the synthesised song is too slow
    assert with_songs["on the beat"] is True                     # judged on the real songs only
    assert with_songs["whole songs not copies"] is False


def test_the_real_model_trains_and_generates_in_the_protocol(dances):
    result = protocol.evaluate(dances[:2], seeds=1, variation=0.0, n_vocab=2, n_music=2, time_split=True)
    names = [f["name"] for f in result.folds]
    assert names == ["leave out song", "leave out b", "song: last third"]
    assert result.folds[0]["notes"]  # leaving out the only song: a music-free model
    # with music or without, the model's vocabularies are chosen as generation chooses them
    assert all(set(f["methods"]) >= {"model", "cut_and_paste", "real"} for f in result.folds)
    for fold in result.folds:
        run = fold["methods"]["model"]["runs"][0]
        assert all(np.isfinite(run[m]) for m, _, _ in protocol.METRIC_COLUMNS)
        assert fold["vocab_sizes"] == [2]


def test_prior_sequences_follow_the_chain_and_the_seed():
    k = 4
    cycle = np.full((k, k), -np.inf)
    for a in range(k):
        cycle[a, (a + 1) % k] = 0.0  # a -> a + 1 surely
    start = np.array([-np.inf, -np.inf, 0.0, -np.inf])
    seq = eval_methods.sample_prior_sequence(start, cycle, 9, seed=5)
    np.testing.assert_array_equal(seq, (2 + np.arange(9)) % k)
    uniform = np.full((k, k), np.log(1.0 / k))
    a = eval_methods.sample_prior_sequence(np.log(np.full(k, 0.25)), uniform, 200, seed=1)
    b = eval_methods.sample_prior_sequence(np.log(np.full(k, 0.25)), uniform, 200, seed=1)
    c = eval_methods.sample_prior_sequence(np.log(np.full(k, 0.25)), uniform, 200, seed=2)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert set(a.tolist()) == set(range(k))


def test_matplotlib_is_not_imported_by_the_core():
    import subprocess
    import sys

    code = ("import sys; import machinedancing.core.evaluation.protocol, machinedancing.core.evaluation.report, machinedancing.core.cli.evaluation; "
            "assert 'matplotlib' not in sys.modules")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def _wave_vmd(path, last_frame, *, extra_key=None):
    """A VMD whose centre and upper body swing until ``last_frame`` (and one key at ``extra_key``)."""
    from machinedancing.core.motion import vmd, vmd_file

    frames = np.arange(0, last_frame + 1, 6)
    spin = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), 0.6 * np.sin(frames / 7.0))
    tracks = [vmd.BoneTrack.linear("上半身", frames, None, spin),
              vmd.BoneTrack.linear("センター", frames, np.c_[np.sin(frames / 11.0), np.zeros((frames.size, 2))])]
    if extra_key is not None:
        tracks.append(vmd.BoneTrack.linear("頭", [0, extra_key]))
    vmd_file.write_vmd(vmd.VmdMotion.from_bone_tracks(tracks), path)


def test_load_dances_takes_the_training_windows(tmp_path):
    """Evaluation's dances are training's (training_data.dance_windows): same bars, poses and music;
    pose_at is the bake at the frames a song time maps to (audio_offset_frames + 30 t)."""
    import choreography

    from machinedancing.core import pipeline
    from machinedancing.core.music.beats import read_beats_file

    y, sr, grid = choreography.song(choreography.arrangement(10, seed=4), 128.0, seed=4)
    choreography.write_song_wav(tmp_path / "song.wav", y, sr)
    choreography.write_beats(tmp_path / "song.beats.txt", grid)
    _wave_vmd(tmp_path / "with_song.vmd", 20 + 30 * int(len(y) / sr))
    _wave_vmd(tmp_path / "no_song.vmd", 700)
    manifest = tmp_path / "m.toml"
    manifest.write_text('[[dance]]\nname = "sung"\nvmd = "with_song.vmd"\naudio = "song.wav"\n'
                        'audio_offset_frames = 20.0\nbeats_file = "song.beats.txt"\n'
                        '[[dance]]\nname = "plain"\nvmd = "no_song.vmd"\nbpm = 150.0\ndownbeat_frame = 3.0\n',
                        encoding="utf-8")
    evaluated = eval_folds.load_dances(manifest)
    trained = pipeline.prepare_training_set(manifest)
    assert [d.name for d in evaluated] == ["sung", "plain"] and evaluated[0].has_music
    for e, t in zip(evaluated, trained):
        np.testing.assert_array_equal(e.bars, t.bars)
        np.testing.assert_allclose(e.pose_windows, t.pose_windows, rtol=0, atol=1e-12)
        assert (e.music_windows is None) == (t.music_windows is None)
        if e.music_windows is not None:
            np.testing.assert_allclose(e.music_windows, t.music_windows, rtol=0, atol=1e-12)
        np.testing.assert_allclose(e.pose_at(window_times(e.grid, e.bars).reshape(-1)),
                                   e.pose_windows.reshape(-1, POSE_DIM), atol=1e-5)
    sung = evaluated[0]
    assert sung.info["audio_offset_frames"] == 20.0 and sung.info["audio"] == "song.wav"
    np.testing.assert_array_equal(sung.grid.times, read_beats_file(tmp_path / "song.beats.txt").times)  # song s


def test_load_dances_refuses_what_training_refuses(tmp_path):
    """A stray key an hour after the dance (training's TrainingDataError: the evaluation baked it all)."""
    from machinedancing.core.errors import TrainingDataError

    _wave_vmd(tmp_path / "stray.vmd", 600, extra_key=120_000)
    manifest = tmp_path / "m.toml"
    manifest.write_text('[[dance]]\nvmd = "stray.vmd"\nbpm = 120.0\ndownbeat_frame = 0.0\n', encoding="utf-8")
    with pytest.raises(TrainingDataError, match="start_frame / end_frame") as err:
        eval_folds.load_dances(manifest)
    assert "stray.vmd" in str(err.value) and "\n" not in str(err.value)


def test_evaluate_command_reports_a_missing_manifest(tmp_path, capsys):
    from machinedancing.core.cli import dispatch as cli

    code = cli.main(["evaluate", str(tmp_path / "nope.toml"), "-o", str(tmp_path / "out"), "-q"])
    assert code == 2
    assert "nope.toml" in capsys.readouterr().err
    assert not (tmp_path / "out" / "report.md").exists()


def test_wavefile_time_split_on_the_shared_data(shared_mmd, tmp_path):
    manifest = tmp_path / "wavefile.toml"
    manifest.write_text(f'data_dir = "{shared_mmd.as_posix()}"\n[[dance]]\nname = "wavefile"\n'
                        'vmd = "wavefile_v2.vmd"\naudio = "wavefile_short.mp3"\naudio_offset_frames = 155.0\n',
                        encoding="utf-8")
    (dance,) = eval_folds.load_dances(manifest)
    assert dance.has_music and dance.bars.size > 40
    # the real dance keeps time with its song: better aligned with its beats than, on average,
    # with the same beats moved by a fraction of a beat
    ft = protocol.frame_times_of(dance, 30.0)
    joints = metrics.pose_body_joints(dance.pose_at(ft))
    beat = 60.0 / dance.grid.tempo_bpm()
    on = metrics.beat_alignment(joints, 30.0, dance.grid.times, start_time=ft[0])
    shifted = [metrics.beat_alignment(joints, 30.0, dance.grid.times + f * beat, start_time=ft[0])
               for f in (-0.375, -0.25, -0.125, 0.125, 0.25, 0.375, 0.5)]
    assert on.fact > np.mean([b.fact for b in shifted]) + 0.03
    assert on.bailando > np.mean([b.bailando for b in shifted]) + 0.03
    result = protocol.evaluate([dance], seeds=1, variation=0.0, n_vocab=4, n_music=2)
    (fold,) = result.folds
    assert fold["kind"] == "time split"
    methods = fold["methods"]
    assert set(methods) >= {"model", "cut_and_paste", "retrieval", "real"}
    assert methods["cut_and_paste"]["runs"][0]["copies"] == 1.0
    assert methods["retrieval"]["runs"][0]["copies"] == 1.0
    assert methods["model"]["runs"][0]["novelty"] > protocol.COPY_THRESHOLD
    for key in ("model", "cut_and_paste", "retrieval"):
        assert all(np.isfinite(methods[key]["runs"][0][m]) for m, _, _ in protocol.METRIC_COLUMNS)


def _fold(name, kind, **methods):
    """A fold of hand-made per-seed runs: ``key={metric: [value per seed]}``."""
    out = {}
    for key, values in methods.items():
        n = len(next(iter(values.values())))
        out[key] = {"label": key, "runs": [{m: v[i] for m, v in values.items()} for i in range(n)]}
    return {"name": name, "kind": kind, "methods": out}


def test_targets_are_judged_on_the_fold_means_of_the_measured_numbers():
    model = {"ba_fact": [0.5, 0.3], "ba_bailando": [0.2, 0.2], "jerk_joins": [100.0, 300.0],
             "jerk_inside": [50.0, 50.0], "novelty": [0.4, 0.6], "copies": [0.0, 0.0],
             "fid_k": [10.0, 14.0], "fid_g": [5.0, 5.0]}
    cut = {"ba_fact": [0.4, 0.4], "ba_bailando": [0.3, 0.1], "jerk_joins": [1000.0, 1000.0],
           "jerk_inside": [900.0, 900.0], "novelty": [0.0, 0.0]}
    result = protocol.EvaluationResult(folds=[
        _fold("a", "leave-one-out", model=model, cut_and_paste=cut),
        _fold("b", "time split", model=dict(model, ba_fact=[0.1, 0.1]), cut_and_paste=cut,
              retrieval={"fid_k": [11.0], "fid_g": [4.0]}),
    ], dances=[], settings={})
    targets = {t["target"]: t for t in protocol.check_targets(result)}
    fact = targets["beat alignment (FACT) at least matches cut-and-paste"]
    # fold means: model 0.4 and 0.1, cut-and-paste 0.4 and 0.4 -> 0.25 < 0.4, held in fold a only
    assert fact["model"] == pytest.approx(0.25) and fact["other"] == pytest.approx(0.4)
    assert fact["holds"] is False and "in 1 of 2 folds (not in: b)" in fact["detail"]
    bailando = targets["beat alignment (Bailando) at least matches cut-and-paste"]
    assert bailando["holds"] is True and bailando["model"] == pytest.approx(0.2)   # 0.2 vs 0.2: matches
    joins = targets["jerk at joins over jerk inside at most 1.5"]
    # joins / inside from the fold means: model 200 / 50 = 4 > 1.5, cut-and-paste 1000 / 900
    assert joins["holds"] is False and joins["model"] == pytest.approx(4.0)
    assert "joins / inside: model 4.00 vs cut-and-paste 1.11" in joins["detail"]
    copies_target = "not a copy: at most 5% of windows within 0.05 u of a training window"
    assert targets[copies_target]["holds"] is True
    # the distribution targets only use the folds that have retrieval (b): 12 > 11 missed, 5 > 4 missed
    fid_k = targets["distribution distance (FID_k) no worse than retrieval's"]
    assert fid_k["holds"] is False and fid_k["folds"] == ["b"] and fid_k["model"] == pytest.approx(12.0)
    assert targets["distribution distance (FID_g) no worse than retrieval's"]["holds"] is False

    copies = dict(model, novelty=[0.01, 0.02])
    result = protocol.EvaluationResult(folds=[_fold("a", "leave-one-out", model=copies, cut_and_paste=cut)],
                                         dances=[], settings={})
    targets = {t["target"]: t for t in protocol.check_targets(result)}
    assert targets[copies_target]["holds"] is False      # under the copy threshold
    assert targets["distribution distance (FID_k) no worse than retrieval's"]["holds"] is False   # no retrieval


def test_the_report_shows_the_whole_songs_structure(dances, tmp_path):
    result = protocol.evaluate(dances[:2], seeds=1, variation=0.0, time_split=False, train_model=stand_in_trainer)
    row = {"song": "x", "tempo_bpm": 120.0, "bars": 40, "beat_accent": 0.2, "speed": 5.0, "speed_ratio": 1.0,
           "fact": 0.5, "bailando": 0.5, "fact_shifted": 0.2, "bailando_shifted": 0.2, "beat_ratio": 2.5,
           "distinct_vocabularies": 9, "copies": 0.0}
    structure = {"songs": ["x", "y"], "options": {},
                 "rows": [{"song": "x", "method": "model", "dance": "x", "bars": 40, "repeat_auc": 0.61,
                           "strongest_repeat_percentile": 36.2, "loudness_speed_spearman": 0.07,
                           "emission_advantage": 0.2, "transition_advantage": 2.7}],
                 "across": {"model": {"twins": [[float("nan"), 0.7], [0.6, float("nan")]],
                                      "pairs": [[float("nan"), 0.75], [0.6, float("nan")]]}},
                 "replaced": {"model": {"x": {r: {"pairs_kept": 0.9, "bars_changed": 0.3} for r in
                                              ("reversed", "bars shuffled", "another song", "constant")}}}}
    songs = {"rows": [row], "speeds": {"a": 5.0}, "model": "m", "structure": structure}
    text = eval_report.write_report(result, tmp_path, songs=songs).read_text(encoding="utf-8")
    assert "## Whole songs" in text and "## Structure: does the music direct the dance?" in text
    assert "| x | model | 40 | 0.61 | 36.2 % | 0.07 | 0.20 | 2.70 |" in text
    assert "| model | 60%–70% (median 65%) | 60%–75% (median 68%) |" in text
    targets = {t["target"].split(":")[0]: t["holds"] for t in protocol.check_targets(result, songs)}
    assert targets["repeats danced alike"] is False and targets["the music counts"] is False
    saved = json.loads((tmp_path / "results.json").read_text(encoding="utf-8"))
    assert saved["whole_songs"]["structure"]["rows"][0]["repeat_auc"] == 0.61
