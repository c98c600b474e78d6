# SPDX-License-Identifier: GPL-3.0-or-later
"""Reading a model file: one ``.npz`` (arrays :data:`.generation.ARRAY_SPEC`), checked.

:meth:`.generation.Model.save` writes it atomically; :func:`load_model` reads it with
``allow_pickle=False``, checks the version and every shape and raises
:class:`~..errors.ModelFileError` saying what is wrong.
"""
from __future__ import annotations

import json
import math
import struct
import zipfile
import zlib
from pathlib import Path

import numpy as np

from . import hmm
from ..errors import ModelFileError
from ..motion.skeleton import POSE_BONES, POSE_DIM, POSE_ROTATION_BONES
from .generation import ARRAY_SPEC, FORMAT_NAME, FORMAT_VERSION, MUSIC_DIM, Model
from .gp_clusters import GpClusters
from .standardization import MUSIC_NORMALISATIONS, STD_FLOOR_MUSIC, Standardizer, pose_std_floor

__all__ = ["load_model"]


def _current_feature_settings() -> dict:
    from ..music import audio
    return {"sample_rate": audio.SAMPLE_RATE, "n_fft": audio.N_FFT, "hop_length": audio.HOP_LENGTH,
            "n_mels": audio.N_MELS, "n_mfcc": audio.N_MFCC, "feature_dim": audio.FEATURE_DIM,
            "delta": "first difference of consecutive MFCC frames"}


#: Largest model file member we agree to read (bytes), so a tampered header cannot
#: make us allocate gigabytes.
_MAX_MEMBER_BYTES = 256 * 1024 * 1024


#: What a damaged archive raises while it is read: a bad zip directory, flipped bytes in a member's compressed
#: data (zlib.error), an unknown compression method, an encrypted member, a cut-short member...
_UNREADABLE = (zipfile.BadZipFile, zlib.error, ValueError, OSError, EOFError, NotImplementedError, RuntimeError,
               KeyError, struct.error, IndexError, OverflowError)

#: How far a unit quaternion's norm may stray from 1 (float32 rounding is 1e-7).
_UNIT_TOLERANCE = 1e-3

#: Largest |value| a stored mean window of standardised data may hold.
_MAX_STANDARDISED = 1e6


def _fail(path, what: str) -> ModelFileError:
    return ModelFileError(f"{path}: {what}; retrain it (python -m machinedancing train) "
                          f"or use the bundled model")


def _check_members(path: Path) -> None:
    """Check every .npy header's size against the bytes in the archive before reading."""
    try:
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                if not info.filename.endswith(".npy"):
                    raise _fail(path, f"unexpected member {info.filename!r}: not a MachineDancing model file")
                if info.file_size > _MAX_MEMBER_BYTES:
                    raise _fail(path, f"member {info.filename!r} is implausibly large ({info.file_size} bytes)")
                with zf.open(info) as f:
                    version = np.lib.format.read_magic(f)
                    if version == (1, 0):
                        shape, _, dtype = np.lib.format.read_array_header_1_0(f)
                    elif version == (2, 0):
                        shape, _, dtype = np.lib.format.read_array_header_2_0(f)
                    else:
                        raise _fail(path, f"member {info.filename!r} has an unknown array format {version}")
                    if dtype.hasobject:
                        raise _fail(path, f"member {info.filename!r} holds Python objects (not allowed)")
                    need = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
                    if need > info.file_size:
                        raise _fail(path, f"array {info.filename[:-4]!r} claims shape {shape} but the file "
                                          f"holds fewer bytes (truncated or tampered)")
    except ModelFileError:
        raise
    except _UNREADABLE as exc:
        if isinstance(exc, FileNotFoundError):
            raise ModelFileError(f"{path}: no such model file; give a model trained with "
                                 f"`python -m machinedancing train` (or omit -m for the bundled one)") from None
        raise _unreadable(path, exc) from None


def _unreadable(path, exc: BaseException) -> ModelFileError:
    first = str(exc).splitlines()[0][:120] if str(exc) else "damaged"
    return _fail(path, f"not a readable model file ({type(exc).__name__}: {first})")


def load_model(path) -> Model:
    """Read and check a model file.

    Raises:
        ModelFileError: not a model, another format version, a missing array, a
            wrong dtype or shape, non-finite numbers, inconsistent counts.
    """
    from .windows import GRID_T

    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: no such model file; give a model trained with "
                             f"`python -m machinedancing train` (or omit -m for the bundled one)")
    _check_members(path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except _UNREADABLE as exc:
        raise _unreadable(path, exc) from None
    if "format" not in arrays or arrays["format"].shape != () or str(arrays["format"]) != FORMAT_NAME:
        raise _fail(path, "not a MachineDancing model file (no 'format' marker)")
    version = arrays.get("format_version")
    if version is None or version.shape != () or version.dtype.kind not in "iu":
        raise _fail(path, "the format version is missing")
    if int(version) != FORMAT_VERSION:
        raise ModelFileError(f"{path}: model file format version {int(version)}, but this add-on reads "
                             f"version {FORMAT_VERSION}; retrain the model with this add-on "
                             f"(python -m machinedancing train) or use the bundled model")
    dims = {"S": GRID_T.size, "D": POSE_DIM, "Dm": MUSIC_DIM, "B": len(POSE_BONES), "R": len(POSE_ROTATION_BONES)}
    if "vocab_count" in arrays and arrays["vocab_count"].ndim == 1:
        dims["K"] = arrays["vocab_count"].shape[0]
    if "music_count" in arrays and arrays["music_count"].ndim == 1:
        dims["Kz"] = arrays["music_count"].shape[0]
    for name, (kind, shape) in ARRAY_SPEC.items():
        if name not in arrays:
            raise _fail(path, f"the array {name!r} is missing")
        a = arrays[name]
        ok_kind = a.dtype.kind in ("iu" if kind == "i" else kind)
        if not ok_kind:
            raise _fail(path, f"the array {name!r} has dtype {a.dtype}, expected "
                              f"{ {'f': 'float', 'i': 'integer', 'U': 'text'}[kind] }")
        expected = tuple(dims.get(s, -1) if isinstance(s, str) else s for s in shape)
        if a.shape != expected:
            shown = "(" + ", ".join(f"{s}={dims.get(s, '?')}" if isinstance(s, str) else str(s) for s in shape) + ")"
            raise _fail(path, f"the array {name!r} has shape {a.shape}, expected {shown}")
        if kind == "f" and not np.all(np.isfinite(a)):
            raise _fail(path, f"the array {name!r} holds non-finite numbers")
    if dims.get("K", 0) < 1 or dims.get("Kz", 0) < 1:
        raise _fail(path, "the model has no vocabulary or no music cluster")
    if not np.allclose(arrays["grid_t"], GRID_T, rtol=0, atol=1e-9):
        raise _fail(path, "its window grid differs from this add-on's (windows.GRID_T)")
    if tuple(str(b) for b in arrays["pose_bones"]) != tuple(POSE_BONES):
        raise _fail(path, "its pose layout (bones) differs from this add-on's skeleton")
    for name, floor in (("pose_std", pose_std_floor()), ("music_std", STD_FLOOR_MUSIC)):
        # every fit floors its spreads (standardization.STD_FLOOR_*); far below is damage: a pose_std of
        # 1e-300 danced a dancer standing still, a music_std of 1e-300 one vocabulary for the whole song
        if np.any(arrays[name] < 0.5 * floor):
            raise _fail(path, f"{name} holds spreads below the floor every fit keeps (standardization.STD_FLOOR_*)")
    norms = np.linalg.norm(arrays["quat_reference"], axis=-1)
    if np.any(np.abs(norms - 1.0) > _UNIT_TOLERANCE):
        raise _fail(path, "quat_reference must hold unit quaternions")
    from .gp import NOISE_VAR_MAX_FORMAT_2, THETA_BOUNDS
    lo, hi = np.array(THETA_BOUNDS).T
    hi[0] = max(hi[0], math.log(NOISE_VAR_MAX_FORMAT_2))       # models trained before the bound tightened
    for name in ("vocab_theta", "music_theta"):
        if np.any(arrays[name] < lo - 1e-9) or np.any(arrays[name] > hi + 1e-9):
            raise _fail(path, f"the GP hyperparameters {name!r} lie outside the bounds every fit keeps "
                              f"(gp.THETA_BOUNDS)")
    for name in ("vocab_mean_window", "music_mean_window"):
        # standardised data: training means are a few units; far beyond is damage, and would
        # overflow when de-standardised
        if np.any(np.abs(arrays[name]) > _MAX_STANDARDISED):
            raise _fail(path, f"the array {name!r} holds implausibly large standardised values")
    for name in ("vocab_count", "music_count"):
        if np.any(arrays[name] < 1):
            raise _fail(path, f"{name} must be at least 1 per cluster")
    for name in ("occurrence_counts", "transition_counts", "cooccurrence_counts"):
        if np.any(arrays[name] < 0):
            raise _fail(path, f"{name} must not be negative")
        if not np.any(arrays[name] > 0):
            raise _fail(path, f"{name} are all zero (the model learnt nothing)")
    if np.any(arrays["smoothing"] <= 0):
        raise _fail(path, "the smoothing constants must be positive")
    if not 0.0 <= arrays["speed_target"][1] < 5.0 or abs(arrays["speed_target"][0]) > 10.0:
        raise _fail(path, "its speed target is implausible")
    try:
        metadata = json.loads(str(arrays["metadata_json"]))
        if not isinstance(metadata, dict):
            raise ValueError("not an object")
    except ValueError as exc:
        raise _fail(path, f"its metadata is not valid JSON ({exc})") from None
    if metadata.get("music_normalisation", "song-mean") not in MUSIC_NORMALISATIONS:
        raise _fail(path, f"unknown music normalisation {metadata.get('music_normalisation')!r}")
    features = metadata.get("features")
    current = _current_feature_settings()
    if isinstance(features, dict):
        diff = [k for k in ("sample_rate", "n_fft", "hop_length", "n_mels", "n_mfcc", "feature_dim")
                if k in features and features[k] != current[k]]
        if diff:
            raise _fail(path, f"it was trained with other audio feature settings ({', '.join(diff)})")
    if np.any((arrays["vocab_generated"] != 0) & (arrays["vocab_generated"] != 1)):
        raise _fail(path, "vocab_generated must hold 0 or 1 per vocabulary")
    if np.any(arrays["vocab_spread"] < 0) or np.any(arrays["vocab_spread"] > _MAX_STANDARDISED):
        raise _fail(path, "vocab_spread must be a plausible variance per vocabulary")
    vocab = GpClusters(arrays["vocab_theta"].astype(float), arrays["vocab_count"].astype(np.int64),
                       arrays["vocab_mean_window"].astype(float), arrays["vocab_generated"].astype(bool),
                       arrays["vocab_spread"].astype(float))
    music = GpClusters(arrays["music_theta"].astype(float), arrays["music_count"].astype(np.int64),
                       arrays["music_mean_window"].astype(float))
    counts = hmm.HmmCounts(arrays["occurrence_counts"].astype(float), arrays["transition_counts"].astype(float),
                           arrays["cooccurrence_counts"].astype(float))
    return Model(grid_t=arrays["grid_t"].astype(float), vocab=vocab, music=music, counts=counts,
                 smoothing=arrays["smoothing"], quat_reference=arrays["quat_reference"],
                 pose_standardizer=Standardizer(arrays["pose_mean"].astype(float), arrays["pose_std"].astype(float)),
                 music_standardizer=Standardizer(arrays["music_mean"].astype(float),
                                                 arrays["music_std"].astype(float)),
                 metadata=metadata, path=path, speed_target=arrays["speed_target"].astype(float))
