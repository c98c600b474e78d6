# SPDX-License-Identifier: GPL-3.0-or-later
"""The thumbnails of the Direct part's Alternatives: each vocabulary's move as a small picture.

``core.directing.move_picture`` draws it (stick figures of the vocabulary's posterior mean, pure
numpy); here it becomes an ``ImagePreview`` in a ``bpy.utils.previews`` collection, one per
model + vocabulary (named ``<model digest>:<vocab>``, drawn once), whose ``icon_id`` the Alternatives
menu shows.  The collection is freed on unregister (:func:`free`).  Blender makes no icons without a
UI (``icon_id`` is 0 under ``-b``); the pixels are there all the same.
"""
from __future__ import annotations

import numpy as np

import bpy
import bpy.utils.previews

_COLLECTION = None


def _collection():
    global _COLLECTION
    if _COLLECTION is None:
        _COLLECTION = bpy.utils.previews.new()
    return _COLLECTION


def preview_name(model, vocab: int) -> str:
    from ..core.model.dance_plan import model_digest

    return f"{model_digest(model)[:16]}:{int(vocab)}"


def move_preview(model, vocab: int):
    """The ``ImagePreview`` of vocabulary ``vocab``'s move (drawn the first time it is asked for)."""
    from ..core.directing import move_picture

    previews = _collection()
    name = preview_name(model, vocab)
    if name not in previews:
        picture = move_picture(model, vocab)                       # (S, S, 4), row 0 at the top
        preview = previews.new(name)
        preview.image_size = picture.shape[1], picture.shape[0]
        pixels = np.ascontiguousarray(picture[::-1]).ravel()       # Blender's rows run bottom to top
        preview.image_pixels_float.foreach_set(pixels)
    return previews[name]


def move_icon(model, vocab: int) -> int:
    """The icon id of vocabulary ``vocab``'s thumbnail (0 without a UI)."""
    return int(move_preview(model, vocab).icon_id)


def free() -> None:
    """Free the thumbnails (unregister)."""
    global _COLLECTION
    if _COLLECTION is not None:
        bpy.utils.previews.remove(_COLLECTION)
        _COLLECTION = None
