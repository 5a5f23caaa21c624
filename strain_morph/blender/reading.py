"""Reading meshes out of Blender (main thread): positions as seen, topology, and what would do harm.

Everything here only reads. The source is read from its Basis (the keys are
written relative to it); the target as the viewport shows it, evaluated through
the depsgraph (modifiers, armature pose, its own shape-key mix), or raw when
asked; a shape key of the source can stand for the target.
"""

import time

import bpy
import numpy as np

from .. import core

MODE_NAMES = {
    'EDIT': "Edit Mode", 'EDIT_MESH': "Edit Mode", 'SCULPT': "Sculpt Mode",
    'VERTEX_PAINT': "Vertex Paint", 'WEIGHT_PAINT': "Weight Paint",
    'TEXTURE_PAINT': "Texture Paint", 'PARTICLE_EDIT': "Particle Edit",
}


def mode_name(mode):
    """A user-facing name of an object mode ('SCULPT' -> 'Sculpt Mode')."""
    return MODE_NAMES.get(mode, mode.replace("_", " ").title() + " Mode")


def vertex_positions(mesh):
    """(n, 3) float64 vertex coordinates of ``mesh``."""
    buf = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", buf)
    return buf.reshape(-1, 3).astype(np.float64)


def key_positions(key_block):
    """(n, 3) float64 coordinates of one shape key."""
    buf = np.empty(len(key_block.data) * 3, np.float32)
    key_block.data.foreach_get("co", buf)
    return buf.reshape(-1, 3).astype(np.float64)


def basis_positions(obj):
    """(n, 3) float64 coordinates of ``obj``'s Basis (its reference key, else its vertices)."""
    key = obj.data.shape_keys
    if key is not None and key.reference_key is not None \
            and len(key.reference_key.data) == len(obj.data.vertices):
        return key_positions(key.reference_key)
    return vertex_positions(obj.data)


def polygon_layout(mesh):
    """(loop_total (p,) int, loop_vertex (l,) int): the mesh's faces as vertex lists."""
    totals = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_total", totals)
    loops = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", loops)
    return totals, loops


def triangles(mesh):
    """(t, 3) int64 triangles of ``mesh``'s faces (Blender's loop triangles)."""
    mesh.calc_loop_triangles()
    buf = np.empty(len(mesh.loop_triangles) * 3, np.int32)
    mesh.loop_triangles.foreach_get("vertices", buf)
    return buf.reshape(-1, 3).astype(np.int64)


def matrix(m):
    """A mathutils Matrix as a (4, 4) float64 array."""
    return np.array([list(row) for row in m], dtype=np.float64)


def apply(m, points):
    return points @ m[:3, :3].T + m[:3, 3]


def _layout_problem(sm, tm, s_name, t_name):
    s_tot, s_loops = polygon_layout(sm)
    t_tot, t_loops = polygon_layout(tm)
    if len(s_tot) != len(t_tot) or len(s_loops) != len(t_loops):
        return (f"'{s_name}' has {len(s_tot)} faces, '{t_name}' has {len(t_tot)}: "
                "the target must be an edited copy of the source")
    bad = np.flatnonzero(s_tot != t_tot)
    if len(bad) == 0:
        diff = np.flatnonzero(s_loops != t_loops)
        if len(diff) == 0:
            return None
        starts = np.cumsum(s_tot) - s_tot
        bad = [int(np.searchsorted(starts, diff[0], side="right") - 1)]
    return (f"Face {int(bad[0])} uses different vertices in '{s_name}' and '{t_name}': "
            "the meshes must share their faces")


def mesh_users(obj):
    """Names of the other objects that use ``obj``'s mesh data."""
    mesh = obj.data
    if mesh is None or mesh.users < 2:
        return []
    return sorted(o.name for o in bpy.data.objects if o.data == mesh and o != obj)


def shared_mesh_problem(source, target=None):
    """Why baking onto ``source`` would also change other objects, or None.

    Shape keys live on the mesh data, so a mesh shared with the target or with any
    other object would receive the keys everywhere it is used.
    """
    if target is not None and target != source and target.data == source.data:
        return (f"'{source.name}' and '{target.name}' share the mesh '{source.data.name}' "
                "(a linked duplicate): the bake would change both; make the target "
                "single-user")
    others = [n for n in mesh_users(source) if target is None or n != target.name]
    if others:
        listed = ", ".join(f"'{n}'" for n in others[:3]) + (" ..." if len(others) > 3 else "")
        return (f"The mesh '{source.data.name}' of '{source.name}' is also used by {listed}: "
                f"the bake would change them too; make '{source.name}' single-user")
    return None


def key_problem(source, target_key):
    """Why shape key ``target_key`` of ``source`` cannot be the target, or None."""
    key = source.data.shape_keys
    if key is None:
        return f"'{source.name}' has no shape keys; add one, or choose a target object"
    kb = key.key_blocks.get(target_key)
    if kb is None:
        return f"'{source.name}' has no shape key named '{target_key}'"
    if kb == key.reference_key:
        return (f"'{target_key}' is the Basis of '{source.name}', where the morph starts; "
                "choose another shape key as the target")
    return None


def pair_problem(source, target, target_key=None):
    """One line saying why ``source`` cannot morph into ``target`` (or its key), or None.

    Checks types, emptiness, shared mesh data and identical topology (vertex count,
    face count, vertices of every face in order). Cheap enough for a panel redraw.
    """
    if source is None:
        return "Make the source mesh the active object"
    if source.type != 'MESH':
        return f"Source '{source.name}' is not a mesh"
    if len(source.data.vertices) == 0:
        return f"'{source.name}' has no vertices"
    if len(source.data.polygons) == 0:
        return f"'{source.name}' has no faces"
    if target_key:
        return key_problem(source, target_key) or shared_mesh_problem(source)
    if target is None:
        return "Select a second mesh as the target, set the Target field, or choose a shape key"
    if target.type != 'MESH':
        return f"Target '{target.name}' is not a mesh"
    if target == source:
        return "Source and target are the same object; choose another target"
    if len(target.data.vertices) == 0:
        return f"'{target.name}' has no vertices"
    if len(target.data.polygons) == 0:
        return f"'{target.name}' has no faces"
    shared = shared_mesh_problem(source, target)
    if shared:
        return shared
    sm, tm = source.data, target.data
    if len(sm.vertices) != len(tm.vertices):
        return (f"'{source.name}' has {len(sm.vertices)} vertices, '{target.name}' has "
                f"{len(tm.vertices)}: the target must be an edited copy of the source")
    return _layout_problem(sm, tm, source.name, target.name)


_pair_cache = {}


def pair_problem_cached(source, target, target_key=None, max_age=1.0):
    """:func:`pair_problem` for panel redraws and polls: reused for ``max_age`` seconds.

    Keyed by both meshes and their element counts, so adding or removing elements is
    seen at once; the bake itself always runs the full check (``job.gather``).
    """
    if source is None or source.type != 'MESH' or target_key or target is None \
            or target.type != 'MESH':
        return pair_problem(source, target, target_key)
    key = tuple((o.session_uid, o.data.session_uid, o.data.users, len(o.data.vertices),
                 len(o.data.polygons), len(o.data.loops)) for o in (source, target))
    now = time.monotonic()
    hit = _pair_cache.get(key)
    if hit is not None and now - hit[0] < max_age:
        return hit[1]
    problem = pair_problem(source, target)
    _pair_cache.clear()
    _pair_cache[key] = (now, problem)
    return problem


def _is_uniform(obj):
    s = [abs(v) for v in obj.matrix_world.to_scale()]
    return max(s) - min(s) <= 1e-4 * max(max(s), 1e-12)


def scale_warnings(source, target, space):
    """Warnings about non-uniform object scale that Local space leaves out of the morph."""
    if str(space).upper() != "LOCAL":
        return []
    out = []
    for obj in (source, target):
        if obj is not None and obj.type == 'MESH' and not _is_uniform(obj) \
                and (obj is source or target != source):
            scale = ", ".join(f"{abs(v):.3g}" for v in obj.matrix_world.to_scale())
            out.append(f"'{obj.name}' has a non-uniform scale ({scale}) that Local space "
                       "leaves out; apply the scale or use World space")
    return out


def modifier_note(source):
    """A note when modifiers shown in the viewport act on top of the morph of ``source``."""
    if source is None or source.type != 'MESH':
        return None
    names = [m.name for m in source.modifiers if m.show_viewport]
    if not names:
        return None
    return (f"Modifiers on '{source.name}' ({', '.join(names)}) act on top of the morph, "
            "which starts from its Basis")


def seen_mesh(obj, use_evaluated=True):
    """(positions (n, 3) float64, matrix_world (4, 4), mesh problem or None) of ``obj`` as seen.

    With ``use_evaluated`` the mesh comes through the depsgraph (modifiers, armature
    pose, shape-key mix) and the problem says when modifiers changed its topology
    compared to the mesh data; without it, the raw mesh data.
    """
    if not use_evaluated:
        return vertex_positions(obj.data), matrix(obj.matrix_world), None
    depsgraph = bpy.context.evaluated_depsgraph_get()
    obj_eval = obj.evaluated_get(depsgraph)
    mesh = obj_eval.to_mesh()
    try:
        problem = None
        if len(mesh.vertices) != len(obj.data.vertices):
            problem = (f"The modifiers of '{obj.name}' change its vertex count "
                       f"({len(obj.data.vertices)} to {len(mesh.vertices)}): apply or disable "
                       "them, or turn off Evaluated Target to use the mesh without them")
        elif _layout_problem(obj.data, mesh, obj.name, obj.name + " (evaluated)"):
            problem = (f"The modifiers of '{obj.name}' change its faces: apply or disable "
                       "them, or turn off Evaluated Target to use the mesh without them")
        co = vertex_positions(mesh)
        world = matrix(obj_eval.matrix_world)
    finally:
        obj_eval.to_mesh_clear()
    return co, world, problem


def check_finite(obj_name, pts):
    if not np.isfinite(pts).all():
        raise core.MorphError(f"'{obj_name}' has vertex coordinates that are not finite "
                              "(NaN or infinity)")


def check_different(src, tgt, source_name, target_label, space):
    """Refuse a pair that is identical as seen (nothing would move)."""
    diag = float(np.linalg.norm(src.max(0) - src.min(0))) if len(src) else 0.0
    if np.abs(src - tgt).max() <= 1e-6 * max(diag, 1e-12):
        raise core.MorphError(
            f"'{source_name}' and {target_label} are identical as seen in "
            f"{space.title()} space: there is nothing to morph; pose or edit the target"
            + (", or use World space" if space == "LOCAL" else ""))
