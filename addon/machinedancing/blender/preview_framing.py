# SPDX-License-Identifier: GPL-3.0-or-later
"""What a preview shows and from where: the dancer's meshes, the frames, the camera.

- :func:`dancer_meshes` finds the meshes an armature moves (children, or meshes
  with an Armature modifier on it); :func:`ensure_stick_figure` gives a bare
  armature a simple bone-parented body so there is something to see.
- :func:`animated_points` / :func:`animated_bounds` sample where those meshes
  are over the frames of the dance, so the camera can frame the whole dance.
- :func:`frame_camera` places a perspective camera that sees every sampled
  point with a margin (closed form: per point, the distance it needs).
"""
from __future__ import annotations

import math

import bpy
import numpy as np
from mathutils import Matrix, Vector


CAMERA_NAME = "MachineDancing Preview Camera"


STICK_COLLECTION = "MachineDancing Stick Figure"


def dancer_meshes(armature) -> list:
    """Mesh objects that ``armature`` moves: its mesh children and meshes with an Armature modifier on it."""
    found = []
    for obj in bpy.data.objects:
        if obj.type != "MESH":
            continue
        deformed = any(m.type == "ARMATURE" and m.object == armature for m in obj.modifiers)
        if deformed or _is_descendant(obj, armature):
            found.append(obj)
    return found


def _is_descendant(obj, ancestor) -> bool:
    parent = obj.parent
    while parent is not None:
        if parent == ancestor:
            return True
        parent = parent.parent
    return False


def ensure_stick_figure(armature, scene, radius_fraction: float = 0.08) -> list:
    """Give an armature without a body one: a tapered box per deform bone, parented to the bone.

    Returns the dancer meshes (the existing ones when there are any; then
    nothing is added).
    """
    existing = dancer_meshes(armature)
    if existing:
        return existing
    collection = bpy.data.collections.get(STICK_COLLECTION) or bpy.data.collections.new(STICK_COLLECTION)
    if collection.name not in scene.collection.children:
        scene.collection.children.link(collection)
    height = max(armature.dimensions) or 1.0
    made = []
    for bone in armature.data.bones:
        if not bone.use_deform or bone.length < 1e-6:
            continue
        radius = max(min(bone.length * 0.25, height * radius_fraction * 0.5), height * 0.01)
        mesh = _bone_box_mesh(f"{bone.name} stick", bone.length, radius)
        obj = bpy.data.objects.new(mesh.name, mesh)
        collection.objects.link(obj)
        obj.parent = armature
        obj.parent_type = "BONE"
        obj.parent_bone = bone.name
        # A bone parent sits at the bone's tail; the box runs along the bone's +Y from its head.
        obj.matrix_parent_inverse = Matrix.Translation((0.0, -bone.length, 0.0))
        made.append(obj)
    return made


def _bone_box_mesh(name: str, length: float, radius: float):
    """A box from y=0 to y=length (bone space), narrower at the tail."""
    r0, r1 = radius, radius * 0.7
    verts = [(-r0, 0, -r0), (r0, 0, -r0), (r0, 0, r0), (-r0, 0, r0),
             (-r1, length, -r1), (r1, length, -r1), (r1, length, r1), (-r1, length, r1)]
    faces = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    mesh.update()
    return mesh


def action_frame_range(armature, scene) -> tuple[int, int]:
    """The frames the armature's animation covers (its action's range), else the scene's range."""
    ad = armature.animation_data
    if ad is not None and ad.action is not None:
        lo, hi = ad.action.frame_range
        if hi > lo:
            return int(math.floor(lo)), int(math.ceil(hi))
    return scene.frame_start, scene.frame_end


def song_start_frame(scene) -> float | None:
    """The scene frame at which the first sound strip starts (the song's time 0), or None."""
    sound = first_sound_strip(scene)
    return None if sound is None else float(sound.frame_start)


def first_sound_strip(scene):
    editor = scene.sequence_editor
    if editor is None:
        return None
    strips = editor.strips if hasattr(editor, "strips") else editor.sequences
    sounds = sorted((s for s in strips if s.type == "SOUND"), key=lambda s: (s.channel, s.frame_start))
    return sounds[0] if sounds else None


def animated_points(scene, meshes, frames, max_vertices_per_mesh: int = 400) -> np.ndarray:
    """World positions of the meshes' (evaluated, deformed) vertices at each frame.

    Returns ``(len(frames), P, 3)`` float64 (P = all sampled vertices of all
    meshes; at most ``max_vertices_per_mesh`` evenly chosen per mesh).  The
    scene's current frame is restored.
    """
    if not meshes:
        raise ValueError("no meshes to sample")
    current = scene.frame_current
    per_frame = []
    try:
        for f in frames:
            scene.frame_set(int(f))
            depsgraph = bpy.context.evaluated_depsgraph_get()
            chunks = []
            for obj in meshes:
                evaluated = obj.evaluated_get(depsgraph)
                mesh = evaluated.to_mesh()
                try:
                    n = len(mesh.vertices)
                    if n == 0:
                        continue
                    co = np.empty(n * 3, np.float32)
                    mesh.vertices.foreach_get("co", co)
                    co = co.reshape(n, 3).astype(np.float64)
                    if n > max_vertices_per_mesh:
                        co = co[np.linspace(0, n - 1, max_vertices_per_mesh).astype(int)]
                    world = np.array(evaluated.matrix_world, dtype=np.float64)
                    chunks.append(co @ world[:3, :3].T + world[:3, 3])
                finally:
                    evaluated.to_mesh_clear()
            per_frame.append(np.concatenate(chunks, axis=0))
    finally:
        scene.frame_set(current)
    return np.stack(per_frame, axis=0)


def animated_bounds(scene, meshes, frames) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned world bounds ``(lo (3,), hi (3,))`` of the meshes over ``frames``."""
    points = animated_points(scene, meshes, frames).reshape(-1, 3)
    return points.min(axis=0), points.max(axis=0)


def sample_frames(frames, count: int = 120) -> list[int]:
    """At most ``count`` frames, evenly spaced, always including the first and last."""
    frames = list(frames)
    if len(frames) <= count:
        return frames
    idx = np.unique(np.linspace(0, len(frames) - 1, count).round().astype(int))
    return [frames[i] for i in idx]


def frame_camera(scene, points: np.ndarray, resolution: tuple[int, int], *, margin: float = 0.06,
                 yaw_degrees: float = 20.0, elevation_degrees: float = 8.0, lens_mm: float = 50.0):
    """Place the scene's preview camera so that every point lies inside the frame.

    ``points (N, 3)`` world positions (e.g. all sampled vertices over the
    dance).  The camera looks at the points' bounding-box centre from the front
    (the dancer faces -Y), turned by ``yaw`` and raised by ``elevation``; its
    distance is the smallest at which every point is at least ``margin`` of
    the frame away from each edge, and a lens shift centres the projected box.
    Returns the camera object (also set as ``scene.camera``).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    width, height = resolution
    camera = _preview_camera(scene)
    data = camera.data
    data.type = "PERSP"
    data.lens = lens_mm
    data.sensor_fit = "AUTO"          # the sensor width spans the frame's larger side
    data.shift_x = data.shift_y = 0.0
    half_tan_large = data.sensor_width / (2.0 * lens_mm)
    aspect = width / height
    half_tan_x = half_tan_large if width >= height else half_tan_large * aspect
    half_tan_y = half_tan_large / aspect if width >= height else half_tan_large

    yaw, elevation = math.radians(yaw_degrees), math.radians(elevation_degrees)
    to_camera = np.array([math.sin(yaw) * math.cos(elevation), -math.cos(yaw) * math.cos(elevation),
                          math.sin(elevation)])
    forward = -to_camera
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)

    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    rel = points - centre
    x, y, depth = rel @ right, rel @ up, rel @ forward
    usable = max(1e-3, 1.0 - 2.0 * margin)
    tx, ty = half_tan_x * usable, half_tan_y * usable
    # For a lens shift centring the view on (cu, cv) (tangent units) the distance each point
    # needs is closed-form; alternate it with re-centring on the projected box (a few rounds).
    cu = cv = 0.0
    rounds = 8
    for round_index in range(rounds):
        need_x = np.maximum(x / (tx + cu), -x / (tx - cu)) if tx > abs(cu) else np.full_like(x, np.inf)
        need_y = np.maximum(y / (ty + cv), -y / (ty - cv)) if ty > abs(cv) else np.full_like(y, np.inf)
        distance = float(max((np.maximum(need_x, need_y) - depth).max(), 1e-3))
        if not np.isfinite(distance):
            raise ValueError("cannot frame these points")
        z = depth + distance
        u, v = x / z, y / z
        new_cu, new_cv = 0.5 * (u.max() + u.min()), 0.5 * (v.max() + v.min())
        if round_index == rounds - 1 or (abs(new_cu - cu) < 1e-5 * tx and abs(new_cv - cv) < 1e-5 * ty):
            break  # keep the shift this distance was computed for
        cu, cv = new_cu, new_cv
    near = float(z.min())
    shift_unit = 2.0 * half_tan_large            # Blender's shift: fractions of the frame's larger side
    data.shift_x = float(cu / shift_unit)
    data.shift_y = float(cv / shift_unit)
    data.clip_start = max(1e-3, near * 0.1)
    data.clip_end = max(1000.0, (depth + distance).max() * 200.0)   # the floor reaches the horizon

    location = centre - forward * distance
    basis = np.column_stack([right, up, -forward])     # camera looks down its local -Z
    matrix = Matrix.Identity(4)
    for i in range(3):
        for j in range(3):
            matrix[i][j] = basis[i, j]
        matrix[i][3] = location[i]
    camera.matrix_world = matrix
    scene.camera = camera
    return camera


def _preview_camera(scene):
    camera = bpy.data.objects.get(CAMERA_NAME)
    if camera is None or camera.type != "CAMERA":
        camera = bpy.data.objects.new(CAMERA_NAME, bpy.data.cameras.new(CAMERA_NAME))
    if camera.name not in scene.collection.objects:
        scene.collection.objects.link(camera)
    return camera


def project_points(scene, camera, points: np.ndarray) -> np.ndarray:
    """Pixel coordinates ``(N, 2)`` (x right, y down from the top-left) of world ``points (N, 3)``."""
    from bpy_extras.object_utils import world_to_camera_view
    width = scene.render.resolution_x * scene.render.resolution_percentage / 100.0
    height = scene.render.resolution_y * scene.render.resolution_percentage / 100.0
    out = np.empty((len(points), 2))
    for i, p in enumerate(np.asarray(points, dtype=np.float64)):
        ndc = world_to_camera_view(scene, camera, Vector(p))
        out[i] = ndc.x * width, (1.0 - ndc.y) * height
    return out
