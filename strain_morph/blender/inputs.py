"""A morph's inputs, copied out of Blender on the main thread (plain data for the worker).

:func:`gather` validates the source and the target (an object as seen, or a shape
key of the source) and copies everything the solver needs into numpy arrays; it
only reads. :class:`MorphInputs` is what the worker gets.
"""

from dataclasses import dataclass, field

import bpy
import numpy as np

from .. import core
from .reading import (apply as _apply, basis_positions, check_different, check_finite,
                      key_positions, matrix as _matrix, mode_name, pair_problem, scale_warnings,
                      seen_mesh, triangles)
from ..core.rigid_frame import check_reference_points
from ..core.tetrahedralize import DEFAULT_MESHER, DEFAULT_RESOLUTION
from .records import basis_hash, check_name, key_names

#: A preview: at most this resolution (a bake at this resolution or below previews on its own
#: volume mesh, so what the preview makes is cached for the bake), this many frames, and this
#: looser stop rule and coarser continuation grid of the solver (its five frames are grid
#: points); baked as "<name> Preview" over the frames the full bake would take.
PREVIEW_RESOLUTION = 20
PREVIEW_FRAMES = 5
PREVIEW_SOLVER = {"ftol": 1e-6, "grid_step": 1.0 / 4}
#: The preview's surface keeps the volume's rotations (no local/global rotation fits:
#: ``core.morph_surface``'s ``rotation_fits``).
PREVIEW_ROTATION_FITS = 0
PREVIEW_SUFFIX = " Preview"


def preview_name(name):
    """The name of the preview of bake ``name``: ``"Morph Preview"``."""
    return f"{name}{PREVIEW_SUFFIX}"


@dataclass
class MorphInputs:
    """Plain data for one solve; no bpy objects.

    source, target : (n, 3) float64 in the morph space; faces : (f, 3) int64;
    times : (k,) float64; to_local : (4, 4) float64 taking the morph space to
    the source object's coordinates, or None when they coincide; settings :
    the panel values to store on the object after the bake; name : the bake's
    name; target_key : the source's shape key used as the target, or None;
    basis_hash : ``bake.basis_hash`` of the source when read (checked before
    writing); warnings : non-fatal findings for the user; cache_dir : the
    tetrahedralization cache folder, None for the core's default; preview :
    a coarse morph baked as ``preview_name(settings["name"])``; mesher : the volume
    mesher (``core.morph_surface``'s); solver_options :
    the solver's stop rule (None: the engine's); timeline_frames : how many
    timeline frames the slider's keyframes span (None: one per baked frame).

    A morph through several keys (``sequence.gather_sequence``) also has keys : the K
    (n, 3) shapes, ``source`` first and ``target`` last; key_times : (K,); slider : (k,)
    the slider value of each baked frame; slider_keys : (frame, value) keyframes of the
    slider; tangents : "smooth" | "monotone". None for a morph of two shapes.
    """

    source_name: str
    source_uid: int
    target_name: str
    source: np.ndarray
    target: np.ndarray
    faces: np.ndarray
    times: np.ndarray
    anchors: tuple | None
    interpolation: str
    rigid: str
    resolution: float | None
    frame_start: int
    to_local: np.ndarray | None
    settings: dict = field(default_factory=dict)
    name: str = "Morph"
    target_key: str | None = None
    basis_hash: str | None = None
    warnings: list = field(default_factory=list)
    cache_dir: str | None = None
    preview: bool = False
    mesher: str = DEFAULT_MESHER
    solver_options: dict | None = None
    timeline_frames: int | None = None
    keys: list | None = None
    key_times: np.ndarray | None = None
    slider: np.ndarray | None = None
    slider_keys: list | None = None
    tangents: str = "smooth"
    volume: str = "linear"

    def morph(self, progress=None, cancel=None, solver_options=None):
        """Run the engine on these inputs: ``core.morph_surface``, or ``core.morph_sequence``
        through ``keys``; ``solver_options`` are added to the inputs' own."""
        if self.keys is not None:
            return core.morph_sequence(self.keys, self.faces, self.key_times, self.times,
                                       tangents=self.tangents, progress=progress,
                                       cancel=cancel, **self.solve_kwargs(solver_options))
        return core.morph_surface(self.source, self.target, self.faces, self.times,
                                  progress=progress, cancel=cancel,
                                  **self.solve_kwargs(solver_options))

    def solve_kwargs(self, solver_options=None):
        kwargs = dict(anchors=self.anchors, interpolation=self.interpolation, rigid=self.rigid,
                      volume=self.volume, resolution=self.resolution)
        if self.cache_dir:
            kwargs["cache_dir"] = self.cache_dir
        if self.solver_options or solver_options:
            kwargs["solver_options"] = dict(self.solver_options or {}, **(solver_options or {}))
        if self.mesher != DEFAULT_MESHER:
            kwargs["mesher"] = self.mesher
        if self.preview:
            kwargs["rotation_fits"] = PREVIEW_ROTATION_FITS
        return kwargs


def _cache_dir():
    """The tetrahedralization cache folder from the add-on preferences, or None (the core's)."""
    from .prefs import cache_dir

    return cache_dir()


def _check_choice(value, allowed, what):
    value = str(value).upper()
    if value not in allowed:
        raise core.MorphError(f"{what} must be {' or '.join(allowed)}, not {value!r}")
    return value


def _check_anchors(anchors, src, tgt):
    n = len(src)
    if anchors is not None:
        anchors = tuple(int(a) for a in anchors)
        if len(anchors) != 3:
            raise core.MorphError("Give three reference points A, B, C")
        if all(a < 0 for a in anchors):
            return None
        if any(a < 0 for a in anchors):
            raise core.MorphError("Set all three reference points A, B, C, or none of them "
                                  "for the automatic choice")
        for label, a in zip("ABC", anchors):
            if a >= n:
                raise core.MorphError(f"Reference point {label} is vertex {a}, but the mesh has "
                                      f"only {n} vertices (0 to {n - 1}); pick it again, or "
                                      "clear A, B, C for the automatic choice")
        if len(set(anchors)) < 3:
            raise core.MorphError("Reference points A, B, C must be three different vertices")
        for what, pts in (("source", src), ("target", tgt)):
            check_reference_points(*pts[list(anchors)], what=what)
    return anchors


def gather(source, target, *, target_key=None, name="Morph", frame_start=1, frames=30,
           anchors=None, interpolation="LINEAR", rigid="SLERP", volume="LINEAR", space="LOCAL",
           resolution=None, use_evaluated=True, preview=False, mesher="LATTICE"):
    """Validate the pair and copy the morph's inputs out of Blender.

    The source is read from its Basis; the target as seen (evaluated through the
    depsgraph: modifiers, armature pose, shape-key mix) unless ``use_evaluated``
    is False, which reads its raw mesh. ``target_key`` names a shape key of the
    source to morph into instead of a target object (``target`` is then ignored).
    name : the bake's name; anchors : (a, b, c) vertex indices or None (automatic);
    interpolation 'LINEAR' | 'LENGTH'; rigid 'SLERP' | 'PAPER'; volume 'LINEAR' | 'STRAIN';
    space 'LOCAL' | 'WORLD'; resolution : solver mesh edges along the bounding-box diagonal,
    0 or None for the engine's default; mesher 'LATTICE' | 'FTETWILD' (the volume mesh,
    ``core.morph_surface``'s ``mesher``). Raises :class:`core.MorphError` with a message
    for the user; reads only, never writes. Non-fatal findings (non-uniform scale
    in Local space) are in ``MorphInputs.warnings``.

    preview : a coarse morph of the same pair (resolution at most
    ``PREVIEW_RESOLUTION``, ``PREVIEW_FRAMES`` frames, the looser stop rule and coarser grid
    ``PREVIEW_SOLVER``) baked as ``"<name> Preview"``, its slider keyed over the
    frames the full bake would take; the full bake of ``name`` replaces it. The
    settings stored on the object stay the full bake's; its volume mesh is the lattice
    whatever ``mesher`` says.
    """
    target_key = str(target_key) if target_key else None
    if target_key:
        target = None
    problem = pair_problem(source, target, target_key)
    if problem:
        raise core.MorphError(problem)
    for obj in (source, target):
        if obj is not None and obj.mode != 'OBJECT':
            raise core.MorphError(f"'{obj.name}' is in {mode_name(obj.mode)}; switch to Object "
                                  "Mode to bake")
    for checked in ((name, preview_name(name)) if preview else (name,)):
        check_name(source, checked)        # refused before the solve, not after it
    replaced = (preview_name(name),) if preview else (name, preview_name(name))
    if target_key and any(target_key in key_names(source, n) for n in replaced):
        raise core.MorphError(f"'{target_key}' is a key of the bake '{name}', which this bake "
                              "replaces; choose another shape key or another bake name")
    frames = int(frames)
    if frames < 2:
        raise core.MorphError(f"Frames must be at least 2 (the source and the target), not {frames}")
    interpolation = _check_choice(interpolation, ("LINEAR", "LENGTH"), "Interpolation")
    rigid = _check_choice(rigid, ("SLERP", "PAPER"), "Rigid motion")
    volume = _check_choice(volume, ("LINEAR", "STRAIN"), "Volume")
    space = _check_choice(space, ("LOCAL", "WORLD"), "Space")
    mesher = _check_choice(mesher, ("LATTICE", "FTETWILD"), "Volume Mesh")
    key = source.data.shape_keys
    if key is not None and not key.use_relative:
        raise core.MorphError(f"The shape keys of '{source.name}' are set to Absolute; "
                              "switch them to Relative to bake")

    if space == "WORLD":
        view_layer = getattr(bpy.context, "view_layer", None)
        if view_layer is not None:
            view_layer.update()  # matrix_world after a script moved the objects
    src = basis_positions(source)
    src_world = _matrix(source.matrix_world)
    if target_key:
        tgt, tgt_world = key_positions(key.key_blocks[target_key]), src_world
        target_label = f"its shape key '{target_key}'"
    else:
        tgt, tgt_world, problem = seen_mesh(target, use_evaluated)
        if problem:
            raise core.MorphError(problem)
        target_label = f"'{target.name}'"
    to_local = None
    if space == "WORLD":
        if abs(np.linalg.det(src_world[:3, :3])) < 1e-12:
            raise core.MorphError(f"'{source.name}' has a zero scale; fix its transform or use "
                                  "Local space")
        src, tgt = _apply(src_world, src), _apply(tgt_world, tgt)
        to_local = np.linalg.inv(src_world)
    check_finite(source.name, src)
    check_finite(target.name if target is not None else f"{source.name}: {target_key}", tgt)
    check_different(src, tgt, source.name, target_label, space)
    anchors = _check_anchors(anchors, src, tgt)

    res = float(resolution) if resolution else None
    full_frames, full_res = frames, res
    timeline_frames = solver_options = None
    if preview:
        res = min(res or DEFAULT_RESOLUTION, float(PREVIEW_RESOLUTION))
        frames, timeline_frames = min(frames, PREVIEW_FRAMES), frames
        solver_options = dict(PREVIEW_SOLVER)
    target_name = target.name if target is not None else source.name
    settings = dict(target=target_name, target_key=target_key or "", name=name,
                    frames=full_frames, frame_start=int(frame_start),
                    anchors=anchors or (-1, -1, -1), interpolation=interpolation, rigid=rigid,
                    volume=volume, space=space, mesher=mesher,
                    resolution=int(round(full_res)) if full_res else None,
                    use_evaluated=bool(use_evaluated))
    return MorphInputs(
        source_name=source.name, source_uid=source.session_uid, target_name=target_name,
        source=src, target=tgt, faces=triangles(source.data),
        times=np.linspace(0.0, 1.0, frames), anchors=anchors,
        interpolation=interpolation.lower(), rigid=rigid.lower(), volume=volume.lower(),
        resolution=res, frame_start=int(frame_start), to_local=to_local, settings=settings,
        name=preview_name(name) if preview else name, preview=bool(preview),
        mesher=DEFAULT_MESHER if preview else mesher.lower(),
        solver_options=solver_options, timeline_frames=timeline_frames,
        target_key=target_key, basis_hash=basis_hash(source),
        warnings=scale_warnings(source, target, space), cache_dir=_cache_dir())


def gather_for_anchors(source, target=None, *, target_key=None, resolution=None, space="LOCAL",
                       use_evaluated=True, mesher="LATTICE"):
    """Inputs for finding the engine's automatic A, B, C on ``source`` (a zero-time solve).

    The choice depends on the solver's tet mesh and on how the shape moves, so it
    runs the surface pipeline at t = 0 towards ``target`` (or the shape key
    ``target_key``) as the bake would; without either, towards the source itself.
    The tetrahedralization and the target fit are cached and reused by the bake.
    Raises :class:`core.MorphError`.
    """
    if target is not None or target_key:
        inputs = gather(source, target, target_key=target_key, frames=2, space=space,
                        resolution=resolution, use_evaluated=use_evaluated, mesher=mesher)
        inputs.times = np.zeros(1)
        inputs.settings = {}
        return inputs
    if source is None or source.type != 'MESH':
        raise core.MorphError("Make the source mesh the active object")
    if len(source.data.vertices) < 3 or len(source.data.polygons) == 0:
        raise core.MorphError(f"'{source.name}' needs faces and at least three vertices")
    src = basis_positions(source)
    check_finite(source.name, src)
    res = float(resolution) if resolution else None
    return MorphInputs(
        source_name=source.name, source_uid=source.session_uid, target_name=source.name,
        source=src, target=src, faces=triangles(source.data), times=np.zeros(1), anchors=None,
        interpolation="linear", rigid="slerp", volume="linear", resolution=res, frame_start=0,
        to_local=None, settings={}, cache_dir=_cache_dir(),
        mesher=_check_choice(mesher, ("LATTICE", "FTETWILD"), "Volume Mesh").lower())
