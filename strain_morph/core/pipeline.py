"""Strain-field morph of a tetrahedral mesh: paper sections 5.1-5.5 end to end.

1. check the input; orient every rest tetrahedron positively;
2. split the mesh into connected pieces; each piece gets its own A, B, C
   (the user's for the piece that holds them, automatic for the others) and
   its canonical frames in source and target (5.1), and its own gauge for the
   solve (three corners of one well-shaped tet, ``gauge``);
3. compute the target strain in the source's canonical axes (eq. 1-3);
4. interpolate the strain (eq. 4 or 20-22) and every tet's volume ratio (linearly, the
   target of the solver's volume term) and solve for the positions, placed by
   the gauge (eq. 5-8), marching from t = 0 over a grid of times set by the path, warm started
   (sub-stepping where a step fails); each grid point also gets the path's tangent
   dX/dt, and the next one starts from the cubic Hermite extrapolation of the last
   two; a requested time between grid points is their Hermite interpolation where
   the path is smooth, and is solved from there elsewhere, so no frame depends on
   which other times were requested (:func:`.continuation.march`);
5. place each solved shape canonically by its own A, B, C and add the interpolated
   rigid motion back (eq. 9-12, or slerp).

Steps 2-5 are :func:`morph_keys`, shared with the morph through several keys
(``sequence``): the strain at t, the rigid motion at t and the path of vertices in no
tetrahedron are plugged in; the keys are points of the grid where the frame is exact.
"""

from concurrent.futures import Future
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from . import parallel
from .anchors import choose_anchors, collinear
from .checks import check_anchors, check_cells, check_points, check_times
from .continuation import march
from .errors import MorphError
from .gauge import solve_gauge
from .interpolation import METHODS, check_volume, interpolate_strain, interpolate_target
from .meshes import face_pieces, orient_tets
from .region_frame import principal_axes, reference_region, region_frame
from .rigid_frame import canonical_frame, check_reference_points, interpolated_motion, to_canonical
from .solver import StrainSolver
from .strain import green_strain, signed_volumes, volume_ratio

#: C this close (in sine of the angle at A) to the line AB gets a warning.
LINE_SINE = 0.01


@dataclass
class MorphResult:
    """Frames of a morph.

    times : (k,) float64, as given; frames : (k, n, 3) float64 world positions;
    stats : k dicts with "time", "iterations", "energy", "min_volume_ratio",
    "converged", "substeps", "factorizations" (of the Newton matrix, since the frame
    before), and "interpolated": True on a frame that is the Hermite interpolation of the
    grid points around it; warnings : things worth telling the user;
    anchors : (a, b, c) reference vertices used for the main piece.
    """

    times: np.ndarray
    frames: np.ndarray
    stats: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    anchors: tuple = ()


def _check_input(rest, tets, target, times):
    """Checked (rest, tets int64, target, times) of :func:`morph_tets`; MorphError otherwise."""
    rest = check_points(rest, "rest")
    target = check_points(target, "target")
    if rest.shape != target.shape:
        raise MorphError(
            f"rest and target must have the same number of vertices ({len(rest)} != {len(target)})")
    tets = check_cells(tets, len(rest), 4, name="tets", cell="tetrahedron")
    times = check_times(times)
    return rest, tets, target, times


def _orient(rest, target, tets):
    """Flip negatively oriented rest tets; reject degenerate or target-inverted ones."""
    vol = signed_volumes(rest, tets)
    P = rest[tets]
    edge = np.linalg.norm(P[:, [1, 2, 3, 2, 3, 3]] - P[:, [0, 0, 0, 1, 1, 2]], axis=2).max(axis=1)
    flat = np.abs(vol) <= 1e-10 * edge**3
    if np.any(flat):
        raise MorphError(
            f"{int(flat.sum())} tetrahedra have zero volume in the rest shape "
            f"(first: {int(np.argmax(flat))}); remove or re-mesh them")
    tets = orient_tets(rest, tets)
    tvol = signed_volumes(target, tets)
    inverted = tvol <= 0
    if np.any(inverted):
        raise MorphError(
            f"{int(inverted.sum())} tetrahedra are inverted or flat in the target "
            f"(first: {int(np.argmax(inverted))}); a strain morph cannot pass through them")
    return tets


def _pieces(n, tets):
    """Connected-component label of every vertex (n,) and the count."""
    i = np.repeat(tets[:, :1], 3, axis=1).ravel()
    j = tets[:, 1:].ravel()
    graph = coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    return connected_components(graph, directed=False)


def _placed(points, a, b, c):
    """``points`` (k, 3) placed canonically by the positions a, b, c (3,) of A, B, C in the same
    shape (5.1); where A, B, C are collinear there (the frame is undefined, and the march has
    warned) they are returned as they are."""
    try:
        return to_canonical(points, canonical_frame(a, b, c))
    except MorphError:
        return points


#: Vertices within this fraction of the diagonal of their source position in every key are
#: identical there (rounding only).
IDENTICAL = 1e-9


def _volume_shares(points, tets):
    """(n,) each vertex's share of the volume: a quarter of that of each of its tets."""
    vol = np.abs(signed_volumes(points, tets))
    return np.bincount(tets.ravel(), np.repeat(vol / 4.0, 4), minlength=len(points))


def identical_vertices(rest, keys):
    """(n,) bool: the vertices within ``IDENTICAL`` of the diagonal of ``rest`` (n, 3) of their
    position there in every one of ``keys`` (each (n, 3); ``rest`` itself among them or not)."""
    diag = float(np.linalg.norm(rest.max(axis=0) - rest.min(axis=0)))
    return np.all([np.all(np.abs(X - rest) <= IDENTICAL * diag, axis=1) for X in keys], axis=0)


def _still_corners(tets, identical):
    """(n,) bool: the corners of the tets all four of whose corners are ``identical`` (n,)."""
    corners = np.zeros(len(identical), bool)
    corners[tets[identical[tets].all(axis=1)].ravel()] = True
    return corners


def _piece_region(rest, tets, on_piece, weights):
    """The :class:`Region` of one piece (tets (m', 4), vertices ``on_piece`` (n,) bool): its
    vertices with positive ``weights`` (n,) when they hold three off one line, else all its
    vertices by their volume shares; canonical axes: the region's principal axes."""
    w = np.zeros(len(rest)) if weights is None else np.where(on_piece, weights, 0.0)
    if np.count_nonzero(w > 0) < 3 or collinear(rest[w > 0]):
        w = _volume_shares(rest, tets)
    vertices = np.flatnonzero(w > 0)
    return reference_region(rest, vertices, w[vertices],
                            principal_axes(rest[vertices], w[vertices]))


def morph_tets(rest, tets, target, times, *, anchors=None, interpolation="linear",
               rigid="slerp", volume="linear", progress=None, cancel=None, solver_options=None,
               on_frame=None, frame_weights=None):
    """Morph a tet mesh from ``rest`` to ``target`` by strain-field interpolation.

    rest, target : (n, 3) float, the same mesh in source and target shape;
    tets : (m, 4) int (either orientation, consistently non-degenerate);
    times : (k,) sorted floats (0 = source, 1 = target; others extrapolate);
    anchors : (a, b, c) vertex indices for A, B, C (5.1), or None: the corners of the tets
    identical in source and target are then held where they are in every frame when they hold
    three off one line (what is still stays still, exactly, and is the frame), and else the
    frame of each shape is the least-squares rigid motion of a weighted region
    (``region_frame``): the identical vertices, when they hold three off one line, else the
    whole mesh (each vertex weighted by its share of the volume);
    frame_weights : (n,) float >= 0, that region's weights instead (with ``anchors=None``);
    interpolation : "linear" (eq. 4) or "length" (eq. 20-22);
    rigid : "slerp" (default) or "paper" (eq. 9-12);
    volume : "linear" (default: every tet's volume ratio changes at a constant rate, the target
    of the solver's volume term, ``interpolation.interpolate_target``; what the tets enclose
    then follows the linear blend of the two volumes as closely as the strains allow) or
    "strain" (the volume ratio the interpolated strain implies: the paper's shapes exactly
    where the strains are those of a deformation; bent parts swell part way);
    progress : callable(fraction, message), called at least once per frame;
    on_frame : callable(i, frame) with frame i (n, 3) as soon as it is final (in the order the
    continuation reaches them), or None;
    cancel : threading.Event, checked every Newton iteration;
    solver_options : dict of :class:`StrainSolver` keywords (its stop rule: ``xtol``,
    ``ftol``, ``wtol``, ``look``, ``max_iter``; its path: ``predictor``, ``krylov_restarts``,
    ``refresh``), for comparisons with a strict solve or the previous path.
    Returns :class:`MorphResult` with frames (k, n, 3). Raises
    :class:`MorphError` for bad input and :class:`Cancelled` when cancelled.
    """
    rest, tets, target, times = _check_input(rest, tets, target, times)
    if interpolation not in METHODS:
        raise MorphError(f"interpolation must be one of {METHODS}, not {interpolation!r}")
    if rigid not in ("slerp", "paper"):
        raise MorphError(f"rigid must be 'slerp' or 'paper', not {rigid!r}")
    check_volume(volume)
    if anchors is not None:
        anchors = check_anchors(anchors, len(rest))
    tets = _orient(rest, target, tets)

    def strain_model(strains):
        strain1 = strains[1]
        if volume == "strain":
            def target_at(t):
                return interpolate_strain(strain1, t, interpolation)
        else:
            J1 = volume_ratio(strain1)

            def target_at(t):
                return interpolate_target(strain1, t, interpolation, J1)
        for t in (times.max(), times.min()):  # fail early on undefined extrapolation
            target_at(t)
        return target_at

    def blend_model(values):
        return lambda t: (1 - t) * values[0] + t * values[1]

    def motion_model(frames):
        return lambda t: interpolated_motion(frames[0], frames[1], t, rigid)

    return morph_keys(rest, tets, [rest, target], np.array([0.0, 1.0]), times, anchors=anchors,
                      strain_model=strain_model, blend_model=blend_model,
                      motion_model=motion_model,
                      progress=progress, cancel=cancel, solver_options=solver_options,
                      on_frame=on_frame, frame_weights=frame_weights,
                      names=("source", "target"))


def morph_keys(rest, tets, keys, key_times, times, *, anchors, strain_model, blend_model,
               motion_model, progress=None, cancel=None, solver_options=None, names=None,
               on_frame=None, frame_weights=None):
    """The strain morph through keys: pieces, frames, gauge, march, rigid motion (5.1-5.5).

    rest : (n, 3) checked positions; tets : (m, 4) positively oriented in ``rest`` and in
    every key; keys : K (n, 3) shapes, ``keys[0]`` is ``rest``; key_times : (K,) strictly
    increasing with ``key_times[0] == 0`` (the solver's time: the march starts at 0);
    times : (k,) sorted; anchors : checked (a, b, c) or None (the corners of the tets identical
    in every key held where they are, else the frames of a weighted region: ``frame_weights``
    (n,), or the identical vertices, or all, by their volume shares).
    The interpolation is plugged in:

    - ``strain_model(strains)`` with the K (m, 6) key strains in the source's canonical axes
      (the first exactly zero) returns ``strain_at(t) -> (m, 7)``, the solver's target: the
      strain and the volume ratio (``interpolation.interpolate_target``; or (m, 6), the strain
      alone, whose own volume ratio the solver then aims at);
    - ``blend_model(values)`` with K per-key arrays returns ``at(t)``, their interpolation
      (vertices in no tet ride on it);
    - ``motion_model(frames)`` with one piece's K canonical frames returns
      ``motion(t) -> (Q, d)``, ``world = canonical @ Q.T + d``.

    At the key times the frames are the keys exactly. names : what to call each key in errors;
    on_frame : as :func:`morph_tets`.
    Returns :class:`MorphResult`.
    """
    n = len(rest)
    K = len(keys)
    names = names or [f"key {k}" for k in range(K)]
    count, label = _pieces(n, tets)
    used = np.zeros(n, bool)
    used[tets.ravel()] = True
    warnings = []
    if anchors is not None:
        pieces = {int(label[v]) for v in anchors}
        if len(pieces) > 1:
            raise MorphError(
                f"anchors {list(anchors)} lie on different connected pieces of the mesh; "
                "pick A, B and C on one piece")
        if not all(used[v] for v in anchors):
            raise MorphError(f"anchors {list(anchors)} include a vertex that is in no tetrahedron")
    tet_label = label[tets[:, 0]]
    joined = face_pieces(tets)[0] - count
    if joined > 0:
        warnings.append(
            f"{joined} part(s) of the tet mesh meet the rest only at a vertex or an edge: the "
            "strain does not fix how they turn about it, so their motion there is arbitrary "
            "and the solve slow; give them vertices of their own "
            "(strain_morph.core.meshes.split_at_joints) or join them through a triangle")

    # per piece: the canonical frames (5.1) in every key, from A, B, C or from a weighted region,
    # and the solve's gauge (three vertices chosen for a well-posed solve, not for the rigid
    # motion); with automatic frames, the corners of the tets that are identical in every key
    # are held where they are when they hold three off one line (they are the gauge and the
    # frame then: what is still stays still, exactly)
    identical = identical_vertices(rest, keys[1:]) if anchors is None else np.zeros(n, bool)
    still = _still_corners(tets, identical)
    if frame_weights is None and np.any(identical):  # else the identical vertices are the region
        frame_weights = _volume_shares(rest, tets) * identical
    pinned = np.zeros(n, bool)
    frames, piece_anchors, regions, gauges, gauge_frames = [], [], [], [], []
    # where a region places the frames, A, B, C are only reported (a start for choosing them
    # by hand): chosen on another thread while the solve runs
    for p in range(count):
        sel = tet_label == p
        if not np.any(sel):  # isolated vertex: no tetrahedra, carried along rigidly with piece 0
            for lst in (piece_anchors, frames, regions, gauges, gauge_frames):
                lst.append(None)
            continue
        region = None
        if anchors is not None and label[anchors[0]] == p:
            abc = anchors
            for X, what in zip(keys, names):
                check_reference_points(*X[list(abc)], what=what)
            frames.append([canonical_frame(*X[list(abc)]) for X in keys])
        else:
            abc = parallel.aside(choose_anchors, rest, tets[sel], keys[-1])
            held = still & (label == p)
            if np.count_nonzero(held) >= 3 and not collinear(rest[held]):
                pinned |= held
                region = _piece_region(rest, tets[sel], held, _volume_shares(rest, tets[sel]))
            else:
                region = _piece_region(rest, tets[sel], label == p, frame_weights)
            frames.append([region_frame(X, region) for X in keys])
        piece_anchors.append(abc)
        regions.append(region)
        if np.any(pinned[label == p]):  # held where they are: no gauge, the keys as they are
            gauges.append(None)
            gauge_frames.append(None)
            continue
        g = solve_gauge(keys, tets[sel])
        gauges.append(g)
        gauge_frames.append([canonical_frame(*X[list(g)]) for X in keys])
    main = int(label[anchors[0]]) if anchors is not None else int(np.argmax(np.bincount(tet_label)))
    placed_by = [(pa, rg) if pa is not None else (piece_anchors[main], regions[main])
                 for pa, rg in zip(piece_anchors, regions)]
    for p in range(count):  # stray vertices follow the main piece
        if frames[p] is None:
            frames[p], gauge_frames[p] = frames[main], gauge_frames[main]

    # the positions solved for are placed by the gauge; each frame is then placed by its own
    # A, B, C (finish)
    keys_c = [np.empty_like(rest) for _ in range(K)]
    fixed = []
    for p in range(count):
        idx = label == p
        for k, (X, Xc) in enumerate(zip(keys, keys_c)):
            Xc[idx] = X[idx] if gauge_frames[p] is None else to_canonical(X[idx],
                                                                         gauge_frames[p][k])
        if gauges[p] is not None:
            a, b, c = gauges[p]
            fixed += [3 * a, 3 * a + 1, 3 * a + 2, 3 * b + 1, 3 * b + 2, 3 * c + 2]
            for X in keys_c:  # exact zeros for the gauge coordinates
                X[a] = 0.0
                X[b, 1:] = 0.0
                X[c, 2] = 0.0
    held = np.flatnonzero(pinned)
    for X in keys_c[1:]:  # exactly where they are in the source
        X[held] = rest[held]
    unused = np.flatnonzero(~used)
    fixed = np.unique(np.concatenate([np.array(fixed, np.int64),
                                      (3 * held[:, None] + np.arange(3)).ravel(),
                                      (3 * unused[:, None] + np.arange(3)).ravel()]))

    # eq. (1)-(3) in the source's canonical axes (5.1; the least squares of eq. 5 and the
    # length interpolation of eq. 20-22 work on components in those axes); the source's own
    # strain is zero. The positions solved for are placed by the gauge (keys_c), the rest
    # shape that measures their strain is the source placed by its frame (rest_abc).
    rest_abc = np.empty_like(rest)
    for p in range(count):
        idx = label == p
        rest_abc[idx] = to_canonical(rest[idx], frames[p][0])
    strains = [np.zeros((len(tets), 6))] + [green_strain(rest_abc, tets, X) for X in keys[1:]]
    strain_at = strain_model(strains)
    solver = StrainSolver(rest_abc, tets, fixed, **(solver_options or {}))

    # unused vertices ride on the blend of their canonical positions
    unused_at = blend_model([X[unused] for X in keys_c])

    def place(t, X):
        X = X.copy()
        X[unused] = unused_at(t)
        X[held] = rest[held]  # exactly: an extrapolated guess carries their rounding along
        return X

    c_of_piece = [g[2] if g is not None else -1 for g in gauges]

    warned_line = set()

    def keep_branch(X, t):
        """Turn each piece whose gauge vertex g2 fell to y < 0 by 180 degrees about x (5.1:
        y > 0), so that the solve's placement stays on one branch; warns as :func:`check_line`."""
        for p, g2 in enumerate(c_of_piece):
            if g2 >= 0 and X[g2, 1] < 0:
                idx = label == p
                X[idx, 1:] *= -1.0
        check_line(X, t)
        return X

    def check_line(X, t):
        """Warn (once per piece) when C comes close to the line AB in the solved positions X
        at time t, where the frame of 5.1 is nearly undefined and the morph may turn abruptly."""
        for p in range(count):
            if c_of_piece[p] < 0 or regions[p] is not None or p in warned_line:
                continue  # a region's frame is defined whatever the shape
            a, b, c = piece_anchors[p]
            ab, ac = X[b] - X[a], X[c] - X[a]
            if np.linalg.norm(np.cross(ab, ac)) < LINE_SINE * np.linalg.norm(ab) * np.linalg.norm(ac):
                warned_line.add(p)
                warnings.append(
                    f"at t = {t:.3g} the reference point C (vertex {c}) passes within "
                    f"{np.degrees(LINE_SINE):.1f} degrees of the line through A and B; the rigid "
                    "frame is nearly undefined there and the morph may turn abruptly. Choose "
                    "a C farther from that line (e.g. beside A, across the body)")

    exact = {float(s): X for s, X in zip(key_times, keys_c)}
    motions = [motion_model(frames[p]) for p in range(count)]
    pieces = [label == p for p in range(count)]
    world = np.empty((len(times),) + rest.shape)

    def finish(i, X):
        # frame i in world axes: the rigid motion added back (5.4), the keys bit-exact
        check_line(X, float(times[i]))
        hit = np.flatnonzero(key_times == times[i])
        if len(hit):
            world[i] = keys[hit[0]]
        else:
            for idx, motion, (abc, region) in zip(pieces, motions, placed_by):
                Q, d = motion(times[i])
                if region is None:  # placed by the A, B, C given
                    a, b, c = abc
                    canonical = _placed(X[idx], X[a], X[b], X[c])
                else:
                    canonical = to_canonical(X[idx], region_frame(X, region))
                world[i, idx] = canonical @ Q.T + d
        if on_frame is not None:
            on_frame(i, world[i])

    _, stats = march(solver, times, exact, strain_at, place, keep_branch, cancel, warnings,
                     progress, on_frame=finish)
    piece_anchors = [pa.result() if isinstance(pa, Future) else pa for pa in piece_anchors]
    out = world
    main_anchors = piece_anchors[main] if piece_anchors[main] is not None else ()
    return MorphResult(times=times.copy(), frames=out, stats=stats, warnings=warnings,
                       anchors=tuple(main_anchors))
