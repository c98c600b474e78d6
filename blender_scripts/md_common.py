# SPDX-License-Identifier: GPL-3.0-or-later
"""What the headless scripts in ``blender_scripts/`` share: arguments, start-up, errors, outputs.

Every script runs both ways, with the same arguments:

    blender -b --python blender_scripts/SCRIPT.py -- ARGS     (Blender's own binary; ARGS after ``--``)
    python blender_scripts/SCRIPT.py ARGS                      (Python 3.11 with the ``bpy`` module)

:func:`script_argv` picks the script's own arguments in either case.
:func:`load_addon` imports MachineDancing -- the enabled extension when
Blender has it installed, else this checkout's ``addon/machinedancing`` -- and
registers it when needed.  :func:`run` turns bad input into one line on stderr
and exit code 2 (bugs keep their traceback, exit 1).  :func:`staged_outputs`
collects a run's files in a hidden folder and moves them into place only when
everything is written, so a failure leaves nothing half-written.

The steps the scripts chain (a dance scene from a song, saving ``.blend`` +
``.vmd``, a preview render) are here too, so ``generate.py``, ``render_preview.py``,
``batch.py`` and ``demo.py`` stay thin.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import shutil
import sys
import tempfile
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
ADDON_DIR = ROOT / "addon"

AUDIO_SUFFIXES = (".wav", ".flac", ".ogg", ".oga", ".mp3", ".aif", ".aiff", ".m4a")
#: Beats files sit beside a song as ``<song stem>.beats.txt`` (or ``.beats``).
BEATS_SUFFIXES = (".beats.txt", ".beats")


class ScriptError(Exception):
    """Bad input to a script: ``str()`` is the one-line message (what is wrong, what to do)."""


# --------------------------------------------------------------------------- arguments

def script_argv(argv: list[str] | None = None, script: str | None = None) -> list[str]:
    """The script's own arguments, under Blender's binary or plain Python.

    Under ``blender -b --python SCRIPT -- ARGS`` Blender keeps its own
    arguments in ``sys.argv``: the script's are those after the first ``--``
    (none when there is no ``--``).  Under ``python SCRIPT ARGS``,
    ``sys.argv[0]`` is the script and its arguments follow (a leading ``--``
    is dropped, so ``python SCRIPT -- ARGS`` works too).
    """
    argv = list(sys.argv if argv is None else argv)
    if script is None:
        script = getattr(sys.modules.get("__main__"), "__file__", None)
    as_python = bool(argv) and script is not None and _same_file(argv[0], script)
    if as_python:
        rest = argv[1:]
        return rest[1:] if rest[:1] == ["--"] else rest
    return argv[argv.index("--") + 1:] if "--" in argv else []


def _same_file(a: str, b: str) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.abspath(a) == os.path.abspath(b)


class ArgumentParser(argparse.ArgumentParser):
    """argparse that names the script the way it was run in usage and error lines."""

    def __init__(self, script_name: str, **kwargs):
        super().__init__(prog=script_name, **kwargs)


def resolution(text: str) -> tuple[int, int]:
    """``"320x240"`` -> ``(320, 240)`` (even sizes, at least 16 pixels: H.264 needs even sizes)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give the size as WIDTHxHEIGHT, e.g. 320x240") from None
    if w < 16 or h < 16 or w % 2 or h % 2 or w > 7680 or h > 4320:
        raise argparse.ArgumentTypeError(f"{text!r}: width and height must be even, between 16 and 7680x4320")
    return w, h


def add_generation_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("generation")
    g.add_argument("--seed", type=int, default=0, help="random seed of the variation (default 0)")
    g.add_argument("--variation", type=float, default=0.0,
                   help="0 = each vocabulary's mean motion (default); up to 1 adds seeded variety")
    g.add_argument("--model", type=Path, default=None, help="a trained model (.npz); default: the bundled one")
    g.add_argument("--no-repeats", action="store_true",
                   help="do not dance repeated music with its first moves, nor contrasting sections differently")
    g.add_argument("--repeats", choices=("same", "mirror", "vary"), default="same",
                   help="a repeat is danced the same (default), mirrored every other time, or varied")
    g.add_argument("--no-energy", action="store_true",
                   help="the moves' energy does not follow the music's intensity")
    g.add_argument("--every-frame", action="store_true",
                   help="key every frame on every bone (default: sparse bezier keys, like a hand-made "
                        "dance, within the tolerances below)")
    g.add_argument("--rotation-tolerance", type=float, default=1.0, metavar="DEG",
                   help="reduced keys: largest rotation error of any bone, degrees (default 1)")
    g.add_argument("--position-tolerance", type=float, default=0.02, metavar="UNITS",
                   help="reduced keys: largest error of the centre's position, MMD units (default 0.02)")


def add_preview_arguments(parser: argparse.ArgumentParser, *, frames_default: bool) -> None:
    g = parser.add_argument_group("preview render (Workbench)")
    g.add_argument("--resolution", type=resolution, default=(320, 240), metavar="WxH",
                   help="frame size (default 320x240)")
    g.add_argument("--fps", type=float, default=10.0,
                   help="preview frame rate: every round(30/fps)-th frame is rendered (default 10; 30 = all)")
    g.add_argument("--max-seconds", type=float, default=None,
                   help="render only the first SECONDS of the dance (default: all of it)")
    g.add_argument("--start", type=int, default=None, help="first scene frame (default: the dance's first)")
    g.add_argument("--end", type=int, default=None, help="last scene frame (default: the dance's last)")
    g.add_argument("--no-mp4", action="store_true", help="do not write the MP4")
    if frames_default:
        g.add_argument("--no-frames", action="store_true", help="do not keep the PNG frames")
    else:
        g.add_argument("--keep-frames", action="store_true", help="also keep the PNG frames")
    g.add_argument("--sheet-count", type=int, default=12, help="frames on the contact sheet (0: no sheet)")
    g.add_argument("--sheet-columns", type=int, default=4, help="contact sheet columns (default 4)")
    g.add_argument("--no-floor", action="store_true", help="no floor under the dancer")
    g.add_argument("--yaw", type=float, default=20.0, help="camera angle from straight ahead, degrees")
    g.add_argument("--elevation", type=float, default=8.0, help="camera elevation, degrees")


def preview_settings(args, preview_module):
    """``PreviewSettings`` from the arguments of :func:`add_preview_arguments`."""
    if args.fps <= 0:
        raise ScriptError(f"--fps {args.fps}: give a positive frame rate, e.g. 10")
    if args.max_seconds is not None and args.max_seconds <= 0:
        raise ScriptError(f"--max-seconds {args.max_seconds}: give a positive duration")
    keep_frames = (not args.no_frames) if hasattr(args, "no_frames") else bool(args.keep_frames)
    return preview_module.PreviewSettings(
        resolution=args.resolution, fps=args.fps, frame_start=args.start, frame_end=args.end,
        max_seconds=args.max_seconds, floor=not args.no_floor, yaw_degrees=args.yaw,
        elevation_degrees=args.elevation, write_mp4=not args.no_mp4, write_frames=keep_frames,
        sheet_count=max(0, args.sheet_count), sheet_columns=max(1, args.sheet_columns))


# --------------------------------------------------------------------------- start-up

#: Packages this process registered: unregistered before exit (the bpy 4.2 module crashes
#: at interpreter exit while Python classes are still registered).
_registered_here: list = []


def unregister_loaded() -> None:
    """Unregister what :func:`load_addon` registered (safe to call more than once)."""
    while _registered_here:
        package = _registered_here.pop()
        with contextlib.suppress(Exception):
            package.unregister()


class Addon:
    """The loaded MachineDancing package and the modules the scripts use."""

    def __init__(self, package):
        self.package = package
        self.name = package.__name__

    def module(self, dotted: str):
        return importlib.import_module(f"{self.name}.{dotted}")


def load_addon() -> Addon:
    """Import MachineDancing and make sure its classes are registered.

    Prefers an enabled extension/add-on whose module is ``…machinedancing``
    (a user's installed zip, already registered by Blender); else imports
    this checkout's ``addon/machinedancing`` as plain ``machinedancing`` and
    registers it.  Also points numba's cache at a folder that persists, so
    librosa compiles its kernels once.
    """
    import bpy

    package = None
    with contextlib.suppress(Exception):
        for name in bpy.context.preferences.addons.keys():
            if name == "machinedancing" or name.endswith(".machinedancing"):
                package = importlib.import_module(name)
                break
    if package is None:
        if ADDON_DIR.is_dir() and str(ADDON_DIR) not in sys.path:
            sys.path.insert(0, str(ADDON_DIR))
        try:
            package = importlib.import_module("machinedancing")
        except ImportError as exc:
            raise ScriptError(f"cannot import MachineDancing ({exc}); run the script from a checkout "
                              "(addon/ beside blender_scripts/) or install and enable the extension") from None
    if not operator_registered("machinedancing.create_armature"):
        package.register()
        _registered_here.append(package)
    addon = Addon(package)
    if not os.environ.get("NUMBA_CACHE_DIR"):
        cache = ROOT / ".cache" / "numba" if package.__name__ == "machinedancing" and ADDON_DIR.is_dir() else None
        if cache is None:
            with contextlib.suppress(Exception):
                cache = Path(bpy.utils.extension_path_user(package.__name__, path="numba", create=True))
        addon.module("core.music.audio").ensure_numba_cache(cache)
    return addon


def ensure_registered(addon: "Addon") -> None:
    """Register the add-on again if something (e.g. loading factory settings) unregistered it."""
    if not operator_registered("machinedancing.create_armature"):
        addon.package.register()
        _registered_here.append(addon.package)


def operator_registered(idname: str) -> bool:
    import bpy

    category, name = idname.split(".")
    try:
        getattr(getattr(bpy.ops, category), name).get_rna_type()
        return True
    except (AttributeError, KeyError):
        return False


def call_operator(idname: str, **properties) -> None:
    """Run ``bpy.ops.<idname>(**properties)``; an error it reports becomes a :class:`ScriptError`.

    An operator reports bad input as one line (and leaves the scene as it
    was); that line becomes the script's message.  A report that says it is
    a bug is re-raised as it is (the traceback was printed by the operator).
    """
    import bpy

    category, name = idname.split(".")
    op = getattr(getattr(bpy.ops, category), name)
    try:
        result = op(**properties)
    except RuntimeError as exc:
        text = str(exc).strip()
        if "Traceback" in text or "this is a bug" in text:
            raise
        lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
        message = lines[0] if lines else text
        for prefix in ("Error:", "Warning:"):
            if message.startswith(prefix):
                message = message[len(prefix):].strip()
        raise ScriptError(message) from None
    if "FINISHED" not in result:
        raise ScriptError(f"{idname} did not finish ({', '.join(sorted(result))})")


def is_user_error(exc: BaseException) -> bool:
    """Bad input: a :class:`ScriptError` or any ``UserInputError`` (from whichever copy of the package)."""
    return isinstance(exc, ScriptError) or any(c.__name__ == "UserInputError" for c in type(exc).__mro__)


def run(main, script_name: str) -> None:
    """Run ``main(argv) -> int`` and exit with its code: 2 for bad input (one line), 1 for a bug."""
    try:
        code = int(main(script_argv()) or 0)
    except SystemExit as exc:  # argparse: usage errors (2) and --help (0)
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    except KeyboardInterrupt:
        print(f"{script_name}: interrupted", file=sys.stderr)
        code = 130
    except Exception as exc:  # noqa: BLE001 - every failure ends with a clear exit code
        if is_user_error(exc):
            print(f"{script_name}: error: {exc}", file=sys.stderr)
            code = 2
        elif isinstance(exc, OSError):
            where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
            print(f"{script_name}: error: {where}{exc.strerror or exc}", file=sys.stderr)
            code = 2
        else:
            traceback.print_exc()
            print(f"{script_name}: failed with {type(exc).__name__}: {exc} (a bug; please report it)",
                  file=sys.stderr)
            code = 1
    unregister_loaded()
    sys.stdout.flush()
    sys.stderr.flush()
    sys.exit(code)


# --------------------------------------------------------------------------- inputs & outputs

def check_song(path: Path) -> Path:
    """An existing, readable song file, else a :class:`ScriptError` saying what to do."""
    path = Path(path)
    if not path.exists():
        raise ScriptError(f"{path}: no such song; give an existing audio file ({', '.join(AUDIO_SUFFIXES)})")
    if not path.is_file():
        raise ScriptError(f"{path}: is not a file; give an audio file ({', '.join(AUDIO_SUFFIXES)})")
    try:
        with open(path, "rb") as f:
            head = f.read(16)
    except OSError as exc:
        raise ScriptError(f"{path}: cannot be read ({exc.strerror}); check its permissions") from None
    if not head:
        raise ScriptError(f"{path}: the file is empty; give a song")
    return path


def beats_file_for(song: Path, beats_dir: Path | None = None) -> Path | None:
    """The beats file of a song (``<stem>.beats.txt`` beside it or in ``beats_dir``), if there is one."""
    for directory in ([beats_dir] if beats_dir else []) + [song.parent]:
        for suffix in BEATS_SUFFIXES:
            candidate = directory / f"{song.stem}{suffix}"
            if candidate.is_file():
                return candidate
    return None


@contextlib.contextmanager
def staged_outputs(out_dir: Path):
    """Yield a hidden staging folder inside ``out_dir``; move its entries into ``out_dir`` on success.

    Files replace older ones of the same name by a rename; folders replace
    older folders once complete.  On any failure the staging folder is
    removed and ``out_dir`` keeps what it had.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=".machinedancing-stage-", dir=out_dir))
    try:
        yield stage
        mask = os.umask(0)
        os.umask(mask)
        files = [entry for entry in sorted(stage.iterdir()) if not entry.is_dir()]
        fileio = load_addon().module("core.fileio")
        with fileio.all_or_none():          # files: the one writer's rules (modes kept, symlinks followed)
            for entry in files:
                with fileio.atomic_output(out_dir / entry.name) as tmp:
                    shutil.copyfile(entry, tmp)
        for entry in sorted(stage.iterdir()):
            target = out_dir / entry.name
            if entry.is_dir():
                os.chmod(entry, 0o777 & ~mask)
                old = None
                if target.exists():
                    old = out_dir / f".{entry.name}.old-{os.getpid()}"
                    shutil.rmtree(old, ignore_errors=True)
                    os.replace(target, old)
                os.replace(entry, target)
                if old is not None:
                    shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def save_blend(path: Path) -> None:
    """Save the open file as a copy at ``path`` (the session's own file name is kept).

    File paths (the song) stay absolute: the copy is written in a staging
    folder and moved afterwards, so paths made relative to it would break.
    """
    import bpy

    bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False, copy=True, relative_remap=False)
    if not Path(path).is_file():
        raise RuntimeError(f"Blender did not write {path}")


# --------------------------------------------------------------------------- the steps

def new_scene(fps: int = 30):
    """An empty scene at ``fps`` (30: VMD's rate), keeping preferences and registered add-ons."""
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps = fps
    scene.render.fps_base = 1.0
    scene.frame_start = 1
    return scene


def generation_settings(args) -> dict:
    """The ``build_dance_scene`` keyword arguments of :func:`add_generation_arguments`. key and direction
    options."""
    return {"every_frame": bool(args.every_frame), "rotation_tolerance": float(args.rotation_tolerance),
            "position_tolerance": float(args.position_tolerance),
            "follow_repeats": not args.no_repeats, "repeat_mode": args.repeats.upper(),
            "follow_energy": not args.no_energy}


def build_dance_scene(addon: Addon, song: Path, *, beats_file: Path | None = None, seed: int = 0,
                      variation: float = 0.0, model: Path | None = None, every_frame: bool = False,
                      rotation_tolerance: float = 1.0, position_tolerance: float = 0.02,
                      follow_repeats: bool = True, repeat_mode: str = "SAME", follow_energy: bool = True):
    """A new scene with the standard armature dancing to ``song``, through the add-on's operators.

    The song plays from frame 1 (a sound strip when this Blender can load
    sound, else the panel's audio file); beats come from ``beats_file``
    (written as markers) or are detected by ``machinedancing.detect_beats``;
    ``machinedancing.generate_dance`` writes the keys (reduced unless ``every_frame``, within
    the tolerances: degrees, MMD units), following the music as the panel's "The music directs"
    settings say (``follow_repeats``, ``repeat_mode`` SAME / MIRROR / VARY, ``follow_energy``).  Returns ``(scene,
    armature)`` with the scene's frame range set to the dance.
    """
    import bpy

    song = check_song(song)
    if beats_file is not None and not Path(beats_file).is_file():
        raise ScriptError(f"{beats_file}: no such beats file; give a file of beat times (see --help)")
    if model is not None and not Path(model).is_file():
        raise ScriptError(f"{model}: no such model file; give a model trained with `python -m machinedancing train`")
    if not (0.05 <= rotation_tolerance <= 45.0):
        raise ScriptError(f"--rotation-tolerance {rotation_tolerance:g}: give degrees between 0.05 and 45, e.g. 2")
    if not (0.001 <= position_tolerance <= 10.0):
        raise ScriptError(f"--position-tolerance {position_tolerance:g}: give MMD units between 0.001 and 10, "
                          "e.g. 0.05")
    preview_media = addon.module("blender.preview_media")
    markers = addon.module("blender.markers")
    scene = new_scene()
    call_operator("machinedancing.create_armature")
    settings = scene.machinedancing
    armature = settings.target
    if preview_media.audio_supported():
        editor = scene.sequence_editor_create()
        strips = editor.strips if hasattr(editor, "strips") else editor.sequences
        try:
            strips.new_sound(song.stem, str(song.resolve()), 1, 1)
        except RuntimeError as exc:
            raise ScriptError(f"{song}: Blender cannot read this song ({str(exc).strip()}); "
                              "give a wav, flac, ogg or mp3 file") from None
        settings.music_source = "STRIP"
    else:  # e.g. the PyPI bpy 4.2 module, built without audio
        settings.music_source = "FILE"
        settings.audio_file = str(song.resolve())
        settings.audio_start_frame = 1
    if beats_file is not None:
        grid = addon.module("core.music.beats").read_beats_file(beats_file)
        markers.grid_to_markers(scene, grid, 1.0)
    else:
        call_operator("machinedancing.detect_beats")
    settings.seed = seed
    settings.variation = variation
    settings.key_density = "EVERY_FRAME" if every_frame else "REDUCED"
    settings.key_rotation_tolerance = rotation_tolerance
    settings.key_position_tolerance = position_tolerance
    settings.follow_repeats = follow_repeats
    settings.repeat_mode = repeat_mode
    settings.follow_energy = follow_energy
    if model is not None:
        settings.model_source = "FILE"
        settings.model_file = str(Path(model).resolve())
    call_operator("machinedancing.generate_dance")
    action = armature.animation_data.action
    lo, hi = action.frame_range
    scene.frame_start, scene.frame_end = int(lo), int(hi)
    scene.frame_set(int(lo))
    bpy.context.view_layer.objects.active = armature
    return scene, armature


def write_blend_and_vmd(stage: Path, stem: str, armature, *, every_frame: bool = False) -> tuple[Path, Path]:
    """Export the armature's action as ``stage/stem.vmd`` (keyed every frame when ``every_frame``,
    else the action's reduced keys) and save ``stage/stem.blend``."""
    import bpy

    bpy.context.view_layer.objects.active = armature
    vmd = stage / f"{stem}.vmd"
    blend = stage / f"{stem}.blend"
    call_operator("machinedancing.export_vmd", filepath=str(vmd), reduce_keys=not every_frame)
    save_blend(blend)
    return blend, vmd


def render_scene_preview(addon: Addon, scene, armature, stage: Path, stem: str, settings, *, audio=None,
                         audio_start_frame=None):
    """Render the preview of ``armature`` into ``stage`` (``stem.mp4``, ``stem_sheet.png``, frames)."""
    preview = addon.module("blender.preview")

    def progress(fraction, message):
        print(f"MachineDancing preview: {int(100 * fraction):3d}% {message}", flush=True)

    result = preview.render_preview(scene, armature, stage, stem=stem, settings=settings, audio_path=audio,
                                    audio_start_frame=audio_start_frame, progress=progress)
    for warning in result.warnings:
        print(f"MachineDancing preview: warning: {warning}", file=sys.stderr, flush=True)
    return result


def find_dancer(scene, name: str | None = None):
    """The armature to render: ``name``, else the panel's target, else the first animated armature."""
    import bpy

    if name:
        obj = bpy.data.objects.get(name)
        if obj is None or obj.type != "ARMATURE":
            raise ScriptError(f"no armature named {name!r} in the file; give one of: "
                              + ", ".join(o.name for o in bpy.data.objects if o.type == "ARMATURE"))
        return obj
    settings = getattr(scene, "machinedancing", None)
    target = getattr(settings, "target", None) if settings is not None else None
    if target is not None and target.type == "ARMATURE" and target.animation_data and target.animation_data.action:
        return target
    for obj in scene.objects:
        if obj.type == "ARMATURE" and obj.animation_data and obj.animation_data.action:
            return obj
    raise ScriptError("no animated armature in the scene; generate a dance first (generate.py) "
                      "or give a .vmd to render")
