"""Fixtures for tests inside real Blender (the ``bpy`` module).

The add-on is registered once per session (and unregistered at its end); every
test starts from an empty scene. Helpers build small procedural meshes and take
snapshots of everything a bake could touch, to prove "the scene is unchanged".
"""

import math
import threading
import time

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import strain_morph  # noqa: E402
from strain_morph import core  # noqa: E402
from strain_morph.core.pipeline import MorphResult  # noqa: E402


def pytest_collection_modifyitems(config, items):
    here = __file__.rsplit("/", 1)[0]
    for item in items:
        if str(item.fspath).startswith(here):
            item.add_marker(pytest.mark.blender)


@pytest.fixture(scope="session", autouse=True)
def addon():
    strain_morph.register()
    yield
    strain_morph.unregister()


@pytest.fixture(autouse=True)
def empty_scene(addon):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield
    from strain_morph.blender import job

    job.stop_all()


def bar_mesh(name, cuts=2, size=(1.0, 1.0, 3.0)):
    """A closed box surface of quads, subdivided (``cuts`` per edge), scaled to ``size``."""
    import bmesh

    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=1.0)
    bmesh.ops.subdivide_edges(bm, edges=bm.edges[:], cuts=cuts, use_grid_fill=True)
    bmesh.ops.scale(bm, vec=size, verts=bm.verts)
    mesh = bpy.data.meshes.new(name)
    bm.to_mesh(mesh)
    bm.free()
    return mesh


def link(name, mesh):
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def positions(mesh):
    buf = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", buf)
    return buf.reshape(-1, 3).astype(np.float64)


def set_positions(mesh, co):
    mesh.vertices.foreach_set("co", np.asarray(co, np.float32).ravel())
    mesh.update()


def bend(co, angle):
    """Bend a bar along z by ``angle`` radians in the x-z plane (arc of the same length)."""
    co = np.array(co, float)
    z0, z1 = co[:, 2].min(), co[:, 2].max()
    length = z1 - z0
    if abs(angle) < 1e-12:
        return co
    radius = length / angle
    theta = (co[:, 2] - z0) / length * angle
    r = radius - co[:, 0]
    out = co.copy()
    out[:, 0] = radius - r * np.cos(theta)
    out[:, 2] = z0 + r * np.sin(theta)
    return out


@pytest.fixture
def pair():
    """(source, target) bar objects; the target is the source bent by 60 degrees, moved aside.

    The source is active and both are selected, as in the artist's workflow.
    """
    src = link("Source", bar_mesh("SourceMesh"))
    tgt_mesh = src.data.copy()
    tgt_mesh.name = "TargetMesh"
    set_positions(tgt_mesh, bend(positions(src.data), math.radians(60)))
    tgt = link("Target", tgt_mesh)
    tgt.location = (3.0, 0.0, 0.0)
    select(src, tgt)
    return src, tgt


def select(active, *others):
    view_layer = bpy.context.view_layer
    for o in view_layer.objects:
        o.select_set(False)
    for o in (active,) + others:
        o.select_set(True)
    view_layer.objects.active = active


def _curves(id_data):
    from strain_morph.blender.bake import fcurve_collection

    fcs = fcurve_collection(id_data)
    curves = []
    for fc in fcs if fcs is not None else ():
        pts = np.empty(len(fc.keyframe_points) * 2, np.float32)
        fc.keyframe_points.foreach_get("co", pts)
        curves.append((fc.data_path, pts.tobytes()))
    return sorted(curves)


def _drivers(id_data):
    ad = id_data.animation_data
    if ad is None:
        return []
    return sorted((fc.data_path, fc.driver.expression,
                   tuple((v.name, v.type, v.targets[0].id.name if v.targets[0].id else None,
                          v.targets[0].data_path) for v in fc.driver.variables))
                  for fc in ad.drivers)


def snapshot():
    """Everything a bake may change: shape keys (names, values, data), actions, F-curves,
    drivers, the objects' custom properties and animation, the bake records."""
    out = {"objects": sorted(o.name for o in bpy.data.objects),
           "actions": sorted(a.name for a in bpy.data.actions),
           "keys": {}}
    from strain_morph.blender.properties import get_anchors

    for o in bpy.data.objects:
        # custom properties only (Blender 4.2 also lists add-on properties among the keys)
        custom = [k for k in o.keys() if o.bl_rna.properties.get(k) is None]
        out.setdefault("object", {})[o.name] = (
            sorted((k, float(o[k]), sorted(o.id_properties_ui(k).as_dict().items()))
                   for k in custom if isinstance(o[k], (int, float))),
            sorted(custom), _curves(o),
            o.animation_data is not None and o.animation_data.action is not None)
        if o.type != 'MESH':
            continue
        key = o.data.shape_keys
        if key is None:
            out["keys"][o.name] = None
            continue
        blocks = []
        for kb in key.key_blocks:
            buf = np.empty(len(kb.data) * 3, np.float32)
            kb.data.foreach_get("co", buf)
            blocks.append((kb.name, round(kb.value, 6), kb.relative_key.name, buf.tobytes()))
        out["keys"][o.name] = (blocks, _curves(key), _drivers(key), o.active_shape_key_index)
        out.setdefault("settings", {})[o.name] = (
            tuple(get_anchors(o.strain_morph)), o.strain_morph.frames,
            [(b.name, [k.name for k in b.keys]) for b in o.strain_morph.bakes],
            o.strain_morph.bake_info)
    return out


def assert_removed(before):
    """The scene at frame 1 has the shape keys, objects and actions of ``before``: what a
    removed bake made is gone and nothing else changed."""
    bpy.context.scene.frame_set(1)
    gone = snapshot()
    assert gone["keys"] == before["keys"] and gone["object"] == before["object"]
    assert gone["actions"] == before["actions"]


def evaluated_positions(obj, frame, subframe=0.0):
    scene = bpy.context.scene
    scene.frame_set(frame, subframe=subframe)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    mesh = obj.evaluated_get(depsgraph).data
    return positions(mesh)


def known_frames(inputs, seed=0):
    """A MorphResult of k distinct frames for ``inputs``: the linear blend plus a per-frame
    random wobble (not a blend), the first the source and the last the target exactly.

    For tests of the writer, whose job is to put exactly these frames on the timeline.
    """
    rng = np.random.default_rng(seed)
    t = inputs.times[:, None, None]
    frames = (1 - t) * inputs.source + t * inputs.target
    wobble = rng.normal(scale=0.05, size=frames.shape)
    wobble[0] = wobble[-1] = 0.0
    return MorphResult(times=inputs.times, frames=frames + wobble, stats=[], warnings=[])


def evaluated_now(obj):
    """The evaluated mesh of ``obj`` without a frame change (after setting a slider by hand)."""
    obj.update_tag()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    depsgraph.update()
    return positions(obj.evaluated_get(depsgraph).data)


def artist_setup(src):
    """The artist's own work on ``src`` before any bake: a shape key Smile (animated 0.2 at
    frame 1 to 0.7 at frame 20), a keyed location and a custom property. Returns Smile."""
    src.shape_key_add(name="Basis", from_mix=False)
    smile = src.shape_key_add(name="Smile", from_mix=False)
    co = positions(src.data)
    co[:, 0] *= 1.5
    smile.data.foreach_set("co", co.astype(np.float32).ravel())
    for frame, value in ((1, 0.2), (20, 0.7)):
        smile.value = value
        smile.keyframe_insert("value", frame=frame)
    for frame, y in ((1, 0.0), (30, 2.0)):
        src.location = (0.0, y, 0.0)
        src.keyframe_insert("location", frame=frame)
    src["rig_level"] = 0.25
    src.active_shape_key_index = 1
    bpy.context.scene.frame_set(1)          # animated values as the animation gives them
    return smile


def fake_morph(delay=0.0, fail_at=None, steps_per_frame=4, chosen=(0, 1, 2)):
    """A stand-in for ``core.morph_surface``: linear vertex blend with progress, cancel, sleeps.

    For job-runner mechanics only (threads, polls, cancel, errors); bake
    correctness tests use the real core.
    """
    calls = []

    def morph(source, target, faces, times, *, anchors=None, interpolation="linear",
              rigid="slerp", volume="linear", resolution=None, progress=None, cancel=None,
              **mesher):
        calls.append(dict(anchors=anchors, interpolation=interpolation, rigid=rigid,
                          volume=volume, resolution=resolution,
                          thread=threading.current_thread().name, **mesher))
        source, target = np.asarray(source, float), np.asarray(target, float)
        frames = []
        for i, t in enumerate(times):
            for s in range(steps_per_frame):
                if cancel is not None and cancel.is_set():
                    raise core.Cancelled()
                if fail_at is not None and i == fail_at:
                    raise ZeroDivisionError("fake failure in the worker")
                if delay:
                    time.sleep(delay)
                if progress is not None:
                    progress((i + (s + 1) / steps_per_frame) / len(times), f"frame {i + 1}")
            frames.append((1 - t) * source + t * target)
        return MorphResult(times=np.asarray(times, float), frames=np.array(frames),
                           stats=[{} for _ in times], warnings=[],
                           anchors=tuple(anchors) if anchors is not None else chosen)

    morph.calls = calls
    return morph


def drive(j, until=lambda j: False, timeout=120.0):
    """Call ``j.poll()`` as the modal timer would, every 10 ms, until it is done or ``until(j)``.

    Returns (longest gap between two polls in seconds, the progress messages seen).
    """
    from strain_morph.blender import job

    last = time.monotonic()
    longest, messages = 0.0, []
    deadline = last + timeout
    while j.poll() == job.RUNNING and not until(j):
        time.sleep(0.01)
        now = time.monotonic()
        longest = max(longest, now - last)
        last = now
        messages.append(j.message)
        assert now < deadline, "the job did not finish in time"
    return longest, messages


@pytest.fixture
def helpers():
    """Module-level helpers as one namespace (tests import nothing from conftest)."""

    class H:
        pass

    h = H()
    for f in (bar_mesh, link, positions, set_positions, bend, select, snapshot, assert_removed,
              evaluated_positions, evaluated_now, known_frames, artist_setup, fake_morph,
              drive):
        setattr(h, f.__name__, staticmethod(f))
    return h
