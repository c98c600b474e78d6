# SPDX-License-Identifier: GPL-3.0-or-later
"""Errors that reach the user: each says what is wrong and what to do.

Everything raised for bad input (a file, a beat grid, a model, an armature)
derives from :class:`UserInputError`.  The CLI prints ``str(error)`` as one line
on stderr and exits with code 2; Blender operators show it as an error report.
Anything else escaping is a bug.
"""
from __future__ import annotations


class UserInputError(Exception):
    """Bad input from the user; ``str()`` is a one-line message naming the fix."""


class VmdFormatError(UserInputError):
    """A file that is not a well-formed VMD motion.

    Attributes: ``path`` (or None), ``section`` (e.g. "bone keys"), ``offset`` (byte).
    """

    def __init__(self, message: str, *, path=None, section: str = "", offset: int | None = None):
        self.path = path
        self.section = section
        self.offset = offset
        where = []
        if path is not None:
            where.append(str(path))
        if section:
            where.append(f"section {section}")
        if offset is not None:
            where.append(f"byte {offset}")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class AudioError(UserInputError):
    """Audio that cannot be read or used (unreadable, silent, too short)."""


class BeatGridError(UserInputError):
    """A beat grid that cannot be used (too few bars, times not increasing, bad file)."""


class ModelFileError(UserInputError):
    """A model file of another version, with wrong shapes, or not a model at all."""


class TrainingDataError(UserInputError):
    """Training input with no usable dance, or a manifest that cannot be followed."""


class BvhFormatError(UserInputError):
    """A file that is not a well-formed BVH motion capture.

    Attributes: ``path`` (or None), ``line`` (1-based, or None).
    """

    def __init__(self, message: str, *, path=None, line: int | None = None):
        self.path = path
        self.line = line
        where = []
        if path is not None:
            where.append(str(path))
        if line is not None:
            where.append(f"line {line}")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)
