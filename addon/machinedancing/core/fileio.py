# SPDX-License-Identifier: GPL-3.0-or-later
"""Writing output files: every output of the add-on and the CLI goes through :func:`atomic_output`.

What a user can count on, whatever the writer (VMD, npz, model, beats, report, previews):

- **atomic**: the bytes go to a temporary file beside the target, are fsynced, and
  are renamed onto it; a failure or a kill leaves the old file (or none), never half
  of a new one;
- **all or none** for the files of one command: inside :func:`all_or_none` the
  renames wait for the block to end, so a failure writing the second file leaves the
  first one as it was; a commit record lets the next run finish a commit a kill cut
  in the middle;
- **symlinks followed**: a target that is a symlink is written at the link's target
  (the link stays a link), as cp, editors and most tools do;
- **modes kept**: a replaced file keeps its permission bits (and its owner where we
  may); a new file gets the ordinary ``0666 & ~umask``;
- **special files written into**: a character device or a FIFO (``-o /dev/null``) is
  opened and written straight away (no temporary beside it), never replaced by a
  regular file;
- **no leftovers**: temporaries are named ``.NAME~mdPID-XXXX.SUFFIX``; a writer removes
  those of dead processes beside its target (a run killed before its rename), and an
  interrupted CLI removes its own before it exits (:func:`abandon_temporaries`).

Errors writing (a full disk, a parent that is a file, no permission) raise
:class:`~.errors.UserInputError` in one line naming the file.
"""
from __future__ import annotations

import contextlib
import os
import re
import stat
import threading
from pathlib import Path

from .errors import UserInputError

__all__ = ["check_output_path", "atomic_output", "all_or_none", "write_bytes_atomic", "write_text_atomic", "savez_atomic",
           "npz_bytes", "abandon_temporaries", "when_not_committing"]

#: The temporary files' and commit records' names: ``.NAME~mdPID-TOKEN[.SUFFIX]``.
_TEMP_NAME = re.compile(r"^\.(?P<name>.+)~md(?P<pid>\d+)-(?P<token>[0-9a-f]{8})(?P<suffix>\.[^.]*)?$")
_COMMIT_SUFFIX = ".commit"

_state = threading.local()
_live_temporaries: set[str] = set()          # temporaries this process has made and not yet renamed or removed
_committing = 0                              # > 0 while renames are under way (an interrupt waits for them)
_after_commit: list = []                     # what an interrupt asked to do once the renames are done


def check_output_path(path, *, option: str = "", example: str = "") -> None:
    """Refuse an output path that is an existing directory (UserInputError naming it).

    Commands call this before their work, so a bad ``-o`` fails at once;
    :func:`atomic_output` calls it again just before writing.  ``option`` and
    ``example`` (e.g. ``"-o"``, ``"dance.vmd"``) make the hint name the flag.
    """
    if Path(path).is_dir():
        where = f"{option} {path}" if option else str(path)
        hint = f", e.g. {option} {example}" if example else ""
        raise UserInputError(f"{where}: is a directory; give the name of the file to write{hint}")


def _write_error(path, exc: OSError) -> UserInputError:
    reason = exc.strerror or str(exc) or type(exc).__name__
    return UserInputError(f"{path}: could not write it ({reason}); free some disk space, check the folder "
                          f"exists and is writable, or choose another file")


class _Staged:
    """One output being written: its temporary, where it goes, and how."""

    def __init__(self, path: Path, suffix: str | None):
        self.path = path                                    # as the user gave it (for messages)
        self.real = Path(os.path.realpath(path))            # through any symlinks
        check_output_path(path)
        try:
            self.existing = os.stat(self.real)
        except FileNotFoundError:
            self.existing = None
        self.special = self.existing is not None and not stat.S_ISREG(self.existing.st_mode)
        if self.special:                     # a device or a FIFO: written straight into, never replaced
            self.tmp = self.real
            return
        directory = self.real.parent
        directory.mkdir(parents=True, exist_ok=True)
        _remove_leftovers(directory)
        suffix = suffix if suffix is not None else self.real.suffix
        self.tmp = directory / f".{self.real.name}~md{os.getpid()}-{os.urandom(4).hex()}{suffix}"
        fd = os.open(self.tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)   # the umask applies
        _live_temporaries.add(str(self.tmp))
        os.close(fd)
        try:
            if self.existing is not None:
                os.chmod(self.tmp, stat.S_IMODE(self.existing.st_mode))
                with contextlib.suppress(OSError):
                    os.chown(self.tmp, self.existing.st_uid, self.existing.st_gid)
        except BaseException:
            self.discard()
            raise

    def sync(self) -> None:
        if self.special:
            return
        fd = os.open(self.tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

    def publish(self) -> None:
        """Rename the temporary onto the target (a device or FIFO was written already)."""
        if self.special:
            return
        os.replace(self.tmp, self.real)
        _live_temporaries.discard(str(self.tmp))

    def discard(self) -> None:
        if self.special:
            return
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.tmp)
        _live_temporaries.discard(str(self.tmp))


@contextlib.contextmanager
def atomic_output(path, suffix: str | None = None):
    """Yield a temporary path beside ``path``'s target; put it in place only on success.

    The temporary file keeps the target's suffix (``suffix`` overrides it), since
    some writers (``numpy.savez``, Blender's image and movie writers) go by it.  On
    any exception the temporary file is removed and ``path`` is untouched.  Inside
    :func:`all_or_none` the rename waits for the end of that block.

    Raises:
        UserInputError: ``path`` is a directory, or writing failed (disk full, no
            permission...): one line naming the file.
    """
    path = Path(path)
    try:
        staged = _Staged(path, suffix)
    except OSError as exc:
        raise _write_error(path, exc) from None
    group = getattr(_state, "group", None)
    try:
        yield staged.tmp
        staged.sync()
        if group is None:
            _commit([staged])
    except BaseException as exc:
        staged.discard()
        if isinstance(exc, OSError) and (exc.filename is None
                                         or os.fspath(exc.filename) in (str(staged.tmp), str(staged.real))):
            raise _write_error(path, exc) from None     # writing failed (not reading some other file)
        raise
    else:
        if group is not None:
            group.append(staged)


@contextlib.contextmanager
def all_or_none():
    """Every :func:`atomic_output` inside this block is put in place at its end, or none is.

    ``generate -o A.vmd --npz B.npz`` writes both here: a failure writing B leaves the
    old A.  Blocks do not nest (an inner one joins the outer one).
    """
    if getattr(_state, "group", None) is not None:
        yield
        return
    _state.group = group = []
    try:
        yield
    except BaseException:
        for staged in group:
            staged.discard()
        raise
    finally:
        _state.group = None
    try:
        _commit(group)
    except OSError as exc:
        raise _write_error(group[0].path if group else "", exc) from None


def _commit(staged: list[_Staged]) -> None:
    """Put every staged file in place; interrupts wait (see :func:`when_not_committing`)."""
    global _committing
    if not staged:
        return
    import json

    record = None
    renamed = [s for s in staged if not s.special]
    if len(renamed) > 1:                  # a kill between the renames: the next run finishes them
        first = renamed[0].real
        record = first.parent / f".{first.name}~md{os.getpid()}-{os.urandom(4).hex()}{_COMMIT_SUFFIX}"
        data = json.dumps([[str(s.tmp), str(s.real)] for s in renamed]).encode()
        fd = os.open(record, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            os.write(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        _sync_directory(first.parent)
    _committing += 1
    try:
        for s in staged:
            s.publish()
        for directory in {s.real.parent for s in renamed}:
            _sync_directory(directory)
        if record is not None:
            os.unlink(record)
    finally:
        _committing -= 1
        if not _committing:
            while _after_commit:
                _after_commit.pop(0)()


def _sync_directory(directory: Path) -> None:
    with contextlib.suppress(OSError):          # not every file system lets a folder be fsynced
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_leftovers(directory: Path) -> None:
    """Finish the commits and remove the temporaries that dead processes left in ``directory``."""
    try:
        entries = [e for e in os.listdir(directory) if "~md" in e]
    except OSError:
        return
    found = [(e, m) for e in entries if (m := _TEMP_NAME.match(e)) and not _pid_alive(int(m["pid"]))]
    for entry, match in found:                 # commit records first: they name temporaries still needed
        if match["suffix"] != _COMMIT_SUFFIX:
            continue
        record = directory / entry
        import json

        with contextlib.suppress(OSError, ValueError):
            for tmp, target in json.loads(record.read_text()):
                if os.path.exists(tmp):
                    os.replace(tmp, target)
        with contextlib.suppress(OSError):
            os.unlink(record)
    for entry, match in found:
        if match["suffix"] != _COMMIT_SUFFIX:
            with contextlib.suppress(OSError):
                os.unlink(directory / entry)


def abandon_temporaries() -> None:
    """Remove the temporaries this process has open (an interrupted CLI calls this before it exits)."""
    for tmp in list(_live_temporaries):
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        _live_temporaries.discard(tmp)


def when_not_committing(action) -> None:
    """Run ``action()`` now, or right after the renames under way (so an interrupt never splits a commit)."""
    if _committing:
        _after_commit.append(action)
    else:
        action()


def write_bytes_atomic(path, data: bytes, *, suffix: str | None = None) -> None:
    """Write ``data`` to ``path`` (see :func:`atomic_output`; ``suffix``: the temporary's)."""
    with atomic_output(path, suffix=suffix) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)


def write_text_atomic(path, text: str, *, suffix: str | None = None) -> None:
    """Write ``text`` to ``path`` as UTF-8 (see :func:`write_bytes_atomic`)."""
    write_bytes_atomic(path, text.encode("utf-8"), suffix=suffix)


def npz_bytes(arrays: dict, *, compress: bool) -> bytes:
    """The bytes of an ``.npz`` of ``arrays`` (name -> array), as ``numpy.savez[_compressed]`` writes them.

    Built in memory, so a failure writing the file is one OSError, never a ZipFile left
    open (``numpy.savez`` leaves it to ``__del__``, which then prints "Exception ignored").
    """
    import io
    import zipfile

    import numpy as np       # here, so that the CLI's interrupt handler imports this module at once

    buffer = io.BytesIO()
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(buffer, mode="w", compression=method, allowZip64=True) as zf:
        for name, value in arrays.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)
    return buffer.getvalue()


def savez_atomic(path, arrays: dict, *, compress: bool = True) -> None:
    """Write ``arrays`` as an ``.npz`` at ``path`` (see :func:`atomic_output`, :func:`npz_bytes`)."""
    write_bytes_atomic(path, npz_bytes(arrays, compress=compress), suffix=".npz")
