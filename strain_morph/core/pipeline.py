"""Strain-field morph of a tetrahedral mesh: paper sections 5.1-5.5 end to end.

1. check the input; orient every rest tetrahedron positively;
2. split the mesh into connected pieces; each piece gets its own A, B, C
   (the user's for the piece that holds them, automatic for the others) and
   its canonical frames in source and target (5.1);
3. compute the target strain in the source's canonical axes (eq. 1-3);
4. interpolate the strain (eq. 4 or 20-22) and solve for the canonical positions
   (eq. 5-8), marching from t = 0 over a fixed grid of times with warm starts
   (sub-stepping where a step fails); each grid point also gets the path's tangent
   dX/dt, and the next one starts from the cubic Hermite extrapolation of the last
   two; a requested time between grid points is their Hermite interpolation where
   the path is smooth, and is solved from there elsewhere, so no frame depends on
   which other times were requested;
5. add the interpolated rigid motion back (eq. 9-12, or slerp).

Steps 2-5 are :func:`morph_keys`, shared with the morph through several keys
(``sequence``): the strain at t, the rigid motion at t and the path of vertices in no
tetrahedron are plugged in; the keys are points of the grid where the frame is exact.
"""

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .anchors import choose_anchors
from .errors import MorphError
from .interpolation import METHODS, interpolate_strain
from .rigid_frame import canonical_frame, check_reference_points, interpolated_motion, to_canonical
from .solver import StrainSolver
from .strain import det3, green_strain, signed_volumes

#: Spacing of the continuation grid (a long first step from the source can land in another
#: local minimum than the path through many frames).
MAX_STEP = 1.0 / 24
#: Smallest sub-step before a frame is accepted unconverged (with a warning): at most three
#: halvings, which bounds the time a hard frame can take.
MIN_STEP = MAX_STEP / 8
#: A frame between two grid points is their Hermite interpolation when the path is smooth
#: there: when the Hermite extrapolation that predicted the later point missed it by at most
#: this fraction of the diagonal. The interpolation error is about 1/64 of that miss (the
#: h^4 terms of cubic Hermite interpolation half way and extrapolation one step ahead): 2.5e-6
#: of the diagonal, against the 1e-4 a frame may move. (A bent and twisted bar, 80 frames: 75
#: interpolated, all within 5e-7 of the diagonal of a strict solve.)
SMOOTH_MISS = 1.6e-4
#: C this close (in sine of the angle at A) to the line AB gets a warning.
LINE_SINE = 0.01


@dataclass
class MorphResult:
    """Frames of a morph.

    times : (k,) float64, as given; frames : (k, n, 3) float64 world positions;
    stats : k dicts with "time", "iterations", "energy", "min_volume_ratio",
    "converged", "substeps"; warnings : things worth telling the user;
    anchors : (a, b, c) reference vertices used for the main piece.
    """

    times: np.ndarray
    frames: np.ndarray
    stats: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    anchors: tuple = ()


def check_points(a, name):
    """Vertex positions as an (n, 3) float array, n > 0; MorphError naming ``name`` otherwise."""
    try:
        arr = np.asarray(a, dtype=float)
    except (TypeError, ValueError) as exc:
        raise MorphError(f"{name} must be an (n, 3) array of vertex positions") from exc
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise MorphError(f"{name} must have shape (n, 3), got {arr.shape}")
    if len(arr) == 0:
        raise MorphError(f"{name} has no vertices")
    bad = ~np.all(np.isfinite(arr), axis=1)
    if np.any(bad):
        raise MorphError(f"{name} has NaN or infinite coordinates (first at vertex {int(np.argmax(bad))})")
    return arr


def check_times(times):
    """Requested times as a (k,) float array; MorphError unless finite, non-empty and sorted."""
    try:
        times = np.asarray(times, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise MorphError("times must be a sequence of numbers") from exc
    if len(times) == 0:
        raise MorphError("no times requested")
    if not np.all(np.isfinite(times)):
        raise MorphError("times must be finite numbers")
    if np.any(np.diff(times) < 0):
        raise MorphError("times must be sorted in increasing order")
    return times


def _check_input(rest, tets, target, times):
    rest = check_points(rest, "rest")
    target = check_points(target, "target")
    if rest.shape != target.shape:
        raise MorphError(
            f"rest and target must have the same number of vertices ({len(rest)} != {len(target)})")
    tets = np.asarray(tets)
    if tets.ndim != 2 or tets.shape[1] != 4 or len(tets) == 0:
        raise MorphError(f"tets must have shape (m, 4) with m > 0, got {tets.shape}")
    if not np.issubdtype(tets.dtype, np.integer):
        if not np.all(np.isfinite(tets)) or np.any(tets != np.round(tets)):
            raise MorphError("tets must hold integer vertex indices")
    tets = tets.astype(np.int64)
    if tets.min() < 0 or tets.max() >= len(rest):
        bad = int(np.argwhere((tets < 0) | (tets >= len(rest)))[0, 0])
        raise MorphError(
            f"tetrahedron {bad} has a vertex index out of range 0..{len(rest) - 1}: {tets[bad].tolist()}")
    s = np.sort(tets, axis=1)
    if np.any(s[:, 1:] == s[:, :-1]):
        bad = int(np.argwhere(np.any(s[:, 1:] == s[:, :-1], axis=1))[0, 0])
        raise MorphError(f"tetrahedron {bad} repeats a vertex: {tets[bad].tolist()}")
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
    tets = tets.copy()
    neg = vol < 0
    tets[neg] = tets[neg][:, [0, 2, 1, 3]]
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


def check_anchors(anchors, n, what="vertex"):
    """Three distinct in-range indices (A, B, C) as a tuple; MorphError otherwise."""
    try:
        a = np.asarray(anchors).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise MorphError(f"anchors must be three {what} indices (A, B, C)") from exc
    if a.size != 3 or not np.issubdtype(a.dtype, np.number) or not np.all(a == np.round(a)):
        raise MorphError(f"anchors must be three {what} indices (A, B, C)")
    a = a.astype(np.int64)
    if np.any((a < 0) | (a >= n)):
        raise MorphError(f"anchor indices {a.tolist()} are out of range 0..{n - 1}")
    if len(set(a.tolist())) < 3:
        raise MorphError(f"anchors {a.tolist()} must be three different vertices")
    return tuple(int(v) for v in a)


def morph_tets(rest, tets, target, times, *, anchors=None, interpolation="linear",
               rigid="slerp", progress=None, cancel=None, solver_options=None):
    """Morph a tet mesh from ``rest`` to ``target`` by strain-field interpolation.

    rest, target : (n, 3) float, the same mesh in source and target shape;
    tets : (m, 4) int (either orientation, consistently non-degenerate);
    times : (k,) sorted floats (0 = source, 1 = target; others extrapolate);
    anchors : (a, b, c) vertex indices for A, B, C (5.1) or None (automatic);
    interpolation : "linear" (eq. 4) or "length" (eq. 20-22);
    rigid : "slerp" (default) or "paper" (eq. 9-12);
    progress : callable(fraction, message), called at least once per frame;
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
    if anchors is not None:
        anchors = check_anchors(anchors, len(rest))
    tets = _orient(rest, target, tets)

    def strain_model(strains):
        strain1 = strains[1]
        interpolate_strain(strain1, times.max(), interpolation)  # fail early on undefined extrapolation
        interpolate_strain(strain1, times.min(), interpolation)
        return lambda t: interpolate_strain(strain1, t, interpolation)

    def blend_model(values):
        return lambda t: (1 - t) * values[0] + t * values[1]

    def motion_model(frames):
        return lambda t: interpolated_motion(frames[0], frames[1], t, rigid)

    return morph_keys(rest, tets, [rest, target], np.array([0.0, 1.0]), times, anchors=anchors,
                      strain_model=strain_model, blend_model=blend_model,
                      motion_model=motion_model,
                      progress=progress, cancel=cancel, solver_options=solver_options,
                      names=("source", "target"))


def morph_keys(rest, tets, keys, key_times, times, *, anchors, strain_model, blend_model,
               motion_model, progress=None, cancel=None, solver_options=None, names=None):
    """The strain morph through keys: pieces, frames, gauge, march, rigid motion (5.1-5.5).

    rest : (n, 3) checked positions; tets : (m, 4) positively oriented in ``rest`` and in
    every key; keys : K (n, 3) shapes, ``keys[0]`` is ``rest``; key_times : (K,) strictly
    increasing with ``key_times[0] == 0`` (the solver's time: the march starts at 0);
    times : (k,) sorted; anchors : checked (a, b, c) or None (automatic, towards the last key).
    The interpolation is plugged in:

    - ``strain_model(strains)`` with the K (m, 6) key strains in the source's canonical axes
      (the first exactly zero) returns ``strain_at(t) -> (m, 6)``;
    - ``blend_model(values)`` with K per-key arrays returns ``at(t)``, their interpolation
      (vertices in no tet ride on it);
    - ``motion_model(frames)`` with one piece's K canonical frames returns
      ``motion(t) -> (Q, d)``, ``world = canonical @ Q.T + d``.

    At the key times the frames are the keys exactly. names : what to call each key in errors.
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

    # per piece: reference points and canonical frames (5.1) in every key
    frames, piece_anchors = [], []
    for p in range(count):
        sel = tet_label == p
        if not np.any(sel):  # isolated vertex: no tetrahedra, carried along rigidly with piece 0
            piece_anchors.append(None)
            frames.append(None)
            continue
        if anchors is not None and label[anchors[0]] == p:
            abc = anchors
        else:
            abc = choose_anchors(rest, tets[sel], keys[-1])
        for X, what in zip(keys, names):
            check_reference_points(*X[list(abc)], what=what)
        piece_anchors.append(abc)
        frames.append([canonical_frame(*X[list(abc)]) for X in keys])
    main = int(label[anchors[0]]) if anchors is not None else int(np.argmax(np.bincount(tet_label)))
    for p in range(count):  # stray vertices follow the main piece
        if frames[p] is None:
            frames[p] = frames[main]

    keys_c = [np.empty_like(rest) for _ in range(K)]
    fixed = []
    for p in range(count):
        idx = label == p
        for X, Xc, f in zip(keys, keys_c, frames[p]):
            Xc[idx] = to_canonical(X[idx], f)
        if piece_anchors[p] is not None:
            a, b, c = piece_anchors[p]
            fixed += [3 * a, 3 * a + 1, 3 * a + 2, 3 * b + 1, 3 * b + 2, 3 * c + 2]
            for X in keys_c:  # exact zeros for the gauge coordinates
                X[a] = 0.0
                X[b, 1:] = 0.0
                X[c, 2] = 0.0
    rest_c = keys_c[0]
    unused = np.flatnonzero(~used)
    fixed = np.unique(np.concatenate([np.array(fixed, np.int64),
                                      (3 * unused[:, None] + np.arange(3)).ravel()]))

    # eq. (1)-(3) in canonical source axes; the source's own strain is zero
    strains = [np.zeros((len(tets), 6))] + [green_strain(rest_c, tets, X) for X in keys_c[1:]]
    strain_at = strain_model(strains)
    solver = StrainSolver(rest_c, tets, fixed, **(solver_options or {}))

    # unused vertices ride on the blend of their canonical positions
    unused_at = blend_model([X[unused] for X in keys_c])

    def place(t, X):
        X = X.copy()
        X[unused] = unused_at(t)
        return X

    c_of_piece = [pa[2] if pa is not None else -1 for pa in piece_anchors]

    warned_line = set()

    def keep_branch(X, t):
        """Turn each piece whose C fell to y < 0 by 180 degrees about x (5.1: y > 0).

        Also warns (once per piece) when C comes close to the line AB, where
        the frame of 5.1 is nearly undefined and the morph may turn abruptly.
        """
        for p, c in enumerate(c_of_piece):
            if c < 0:
                continue
            if X[c, 1] < 0:
                idx = label == p
                X[idx, 1:] *= -1.0
            a = piece_anchors[p][0]
            if abs(X[c, 1]) < LINE_SINE * np.linalg.norm(X[c] - X[a]) and p not in warned_line:
                warned_line.add(p)
                warnings.append(
                    f"at t = {t:.3g} the reference point C (vertex {c}) passes within "
                    f"{np.degrees(LINE_SINE):.1f} degrees of the line through A and B; the rigid "
                    "frame is nearly undefined there and the morph may turn abruptly. Choose "
                    "a C farther from that line (e.g. beside A, across the body)")
        return X

    exact = {float(s): X for s, X in zip(key_times, keys_c)}
    out, stats = _march(solver, times, exact, strain_at, place, keep_branch, cancel, warnings,
                        progress)

    for p in range(count):  # 5.4: add the rigid motion back
        idx = label == p
        motion = motion_model(frames[p])
        for i in range(len(times)):
            Q, d = motion(times[i])
            out[i, idx] = out[i, idx] @ Q.T + d
    for i in range(len(times)):  # the keys bit-exact
        hit = np.flatnonzero(key_times == times[i])
        if len(hit):
            out[i] = keys[hit[0]]
    main_anchors = piece_anchors[main] if piece_anchors[main] is not None else ()
    return MorphResult(times=times.copy(), frames=out, stats=stats, warnings=warnings,
                       anchors=tuple(main_anchors))


def _march(solver, times, exact, strain_at, place, keep_branch, cancel, warnings, progress):
    """Canonical positions (k, n, 3) and stats at ``times`` by continuation from t = 0.

    exact : {time: canonical positions} known exactly (the keys, 0 among them): grid points
    where W = 0 has its exact minimiser. The continuation runs on a fixed grid from the
    source, t = sign * j * MAX_STEP together with the key times; a requested time between two
    grid points is solved from the grid before it without entering the march. Every frame
    therefore depends on its own time only, never on which other times were requested.
    """
    rest_c = exact[0.0]
    k = len(times)
    out = np.empty((k,) + rest_c.shape)
    stats = [None] * k
    done = [0]

    factored = [solver.factorizations]

    def report(i, info):
        info["factorizations"] = solver.factorizations - factored[0]
        factored[0] = solver.factorizations
        done[0] += 1
        if progress is not None:
            progress(done[0] / k, f"solved t = {times[i]:.3g} ({done[0]} of {k} solver times, "
                                  f"{info['iterations']} Newton iterations)")

    def grid(sign, reach):
        """Grid times (0 first) moving away from 0 in direction ``sign`` up to past ``reach``."""
        pts = [sign * j * MAX_STEP for j in range(int(np.ceil(reach / MAX_STEP)) + 2)]
        keys = [s for s in exact if s * sign > 0]
        for s in keys:  # a grid point on a key is that key
            pts = [s if abs(g - s) < 1e-12 else g for g in pts]
        return np.array(sorted(set(pts) | set(keys), key=lambda g: sign * g))

    tangents = solver.predictor == "tangent"

    def march(order, sign):
        """Solve the times in ``order`` (moving away from t = 0 in direction ``sign``).

        With path tangents (``solver.predictor == "tangent"``) every grid point also gets
        its rate dX/dt: the next grid point starts from the cubic Hermite extrapolation of
        the last two, and a time between two grid points is their Hermite interpolation
        where that extrapolation missed the later point by at most ``SMOOTH_MISS`` of the
        diagonal, and is solved from the interpolation otherwise.
        """
        if not order:
            return
        G = grid(sign, max(abs(float(times[i])) for i in order))
        history = [(0.0, rest_c)]  # (time, canonical positions) of the grid solved so far
        path = {0: (0.0, rest_c, _rate(solver, strain_at, 0.0, rest_c), np.inf)} if tangents else {}
        grid_info = _exact_info(rest_c)
        j, pending, prev_i = 0, 0, None
        for i in order:
            t = float(times[i])
            if prev_i is not None and t == times[prev_i]:  # a repeated time
                out[i], stats[i] = out[prev_i], dict(stats[prev_i])
                report(i, stats[i])
                continue
            near = int(np.argmin(np.abs(G - t)))
            on_grid = abs(t - G[near]) < 1e-9 * MAX_STEP
            last = near if on_grid else int(np.sum(sign * G < sign * t)) - 1
            # the grid up to the last point at or before t; with tangents the next one too
            while j < (last if on_grid or not tangents else last + 1):
                j += 1
                grid_info = _grid_point(float(G[j]), history, path, j)
                pending += grid_info["iterations"]
            if on_grid:
                X, info = history[-1][1], dict(grid_info, iterations=pending)
            elif tangents:
                X, info = _between(solver, strain_at, [path[q] for q in range(max(0, last - 2), last + 2)],
                                   t, place, keep_branch, cancel, warnings)
                info["iterations"] += pending
            else:
                X, info = _advance(solver, strain_at, list(history), t, place, keep_branch,
                                   cancel, warnings)
                info["iterations"] += pending
            info["time"] = t
            pending, prev_i = 0, i
            out[i] = X
            stats[i] = info
            report(i, info)

    def _exact_info(X):
        return dict(iterations=0, energy=0.0, converged=True, substeps=0,
                    min_volume_ratio=float(solver.volume_ratios(X).min()))

    def _grid_point(g, history, path, j):
        """Solve grid point j, time ``g``, from ``history`` and append it (exact at the keys)."""
        if tangents:  # the cubic Hermite extrapolation of the last two grid points
            guess = place(g, _hermite(path[j - 2], path[j - 1], g) if j >= 2 else
                          path[j - 1][1] + (g - path[j - 1][0]) * path[j - 1][2])
        if g in exact:  # W = 0 at the canonical key: the exact minimiser
            X = exact[g]
            info = _exact_info(X)
            history.append((g, X))
            del history[:-3]
            if tangents:
                rate = _rate(solver, strain_at, g, X)
        elif not tangents:
            info = _advance(solver, strain_at, history, g, place, keep_branch, cancel, warnings)[1]
        else:
            X, info = _advance(solver, strain_at, history, g, place, keep_branch, cancel,
                               warnings, first=guess)
            rate = info.pop("rate")
        if tangents:  # a linear first guess says nothing about the h^4 terms
            miss = np.abs(X - guess).max() / solver.L if j >= 2 else np.inf
            path[j] = (g, X, rate, miss)
            path.pop(j - 4, None)
        return info

    march([i for i in range(k) if times[i] >= 0], 1.0)
    march([i for i in range(k - 1, -1, -1) if times[i] < 0], -1.0)
    return out, stats


def _extrapolate(history, t):
    """Positions at time t by polynomial extrapolation through the last solutions.

    history : list of (time, (n, 3) positions), oldest first, distinct times.
    Returns candidates, highest order first (quadratic, then the secant).
    """
    out = []
    for order in (3, 2):
        if len(history) < order:
            continue
        pts = history[-order:]
        X = np.zeros_like(pts[0][1])
        for j, (tj, Xj) in enumerate(pts):
            w = 1.0
            for m, (tm, _) in enumerate(pts):
                if m != j:
                    w *= (t - tm) / (tj - tm)
            X += w * Xj
        out.append(X)
    return out


def _hermite(p0, p1, t):
    """Cubic Hermite interpolation (or extrapolation) at t of two path points (t, X, dX/dt)."""
    t0, X0, V0 = p0[:3]
    t1, X1, V1 = p1[:3]
    h = t1 - t0
    s = (t - t0) / h
    h00, h10 = (1 + 2 * s) * (1 - s) ** 2, s * (1 - s) ** 2
    h01, h11 = s * s * (3 - 2 * s), s * s * (s - 1)
    return h00 * X0 + h10 * h * V0 + h01 * X1 + h11 * h * V1


def _strain_pair(strain_at, t, delta=1e-6):
    """The strain field just before and just after t, (eps*(t0), eps*(t1), t1 - t0): a central
    difference, one-sided where the other side is undefined."""
    try:
        return strain_at(t - delta), strain_at(t + delta), 2 * delta
    except MorphError:
        s = np.sign(t) or 1.0
        return strain_at(t - s * delta), strain_at(t), s * delta


def _rate(solver, strain_at, t, X=None):
    """dX/dt (n, 3) of the path at t: at X, or at the solver's last solution when X is None."""
    return solver.tangent(*_strain_pair(strain_at, t), X)


def _between(solver, strain_at, points, t, place, keep_branch, cancel, warnings):
    """The frame at t between the last two of the grid ``points`` [(t, X, dX/dt, miss), ...].

    Their cubic Hermite interpolation where the path is smooth (the later point's ``miss``,
    see ``SMOOTH_MISS``); otherwise solved from that interpolation (or from the grid before t
    when the interpolation inverts a tetrahedron). The solver's reused factors are put back
    afterwards, so the grid march does not depend on the times asked in between.
    Returns (X, stats dict).
    """
    guess = place(t, _hermite(points[-2], points[-1], t))
    F, _, W = solver.energy_terms(guess, strain_at(t))
    ratio = float(det3(F).min())
    if points[-1][3] <= SMOOTH_MISS and ratio > 0.0:
        return guess, dict(iterations=0, energy=W, converged=True, substeps=0,
                           min_volume_ratio=ratio, interpolated=True)
    state = solver.save_state()
    try:
        if ratio > 0.0:
            X, info = solver.solve(strain_at(t), guess, cancel=cancel)
            if info.converged:
                return keep_branch(place(t, X), t), dict(
                    iterations=info.iterations, energy=info.energy, converged=True, substeps=1,
                    min_volume_ratio=info.min_volume_ratio)
        history = [(p[0], p[1]) for p in points[:-1]]
        return _advance(solver, strain_at, history, t, place, keep_branch, cancel, warnings)
    finally:
        solver.restore_state(state)


def _advance(solver, strain_at, history, t1, place, keep_branch, cancel, warnings, first=None):
    """Continuation from the last solution in ``history`` to t1 with sub-steps.

    history : list of (time, positions) already solved on this march, oldest
    first; the predictor extrapolates from its last three entries, and
    sub-step solutions are appended to it. first : a better start for a full
    step to t1 (the path tangents' prediction); with it, the stats also carry
    "rate", dX/dt at t1 (:meth:`StrainSolver.tangent`). Returns (X, stats dict).
    """
    total_it, substeps, ok = 0, 0, True
    info = None
    rate = None
    t, X = history[-1]
    while t != t1:
        h = t1 - t
        if abs(h) > MAX_STEP:
            h = np.sign(h) * MAX_STEP
        while True:
            tn = t1 if abs(t1 - t - h) < 1e-12 else t + h
            target = strain_at(tn)
            guess = X
            trials = _extrapolate(history, tn)
            if first is not None and tn == t1:
                trials = [first] + trials
            for trial in trials:  # predictor along the path
                trial = place(tn, trial)
                if solver.volume_ratios(trial).min() > 0:
                    guess = trial
                    break
            Xn, info = solver.solve(target, guess, cancel=cancel)
            if not info.converged and guess is not X:  # retry from the last solution
                Xn, info = solver.solve(target, X, cancel=cancel)
            total_it += info.iterations
            if info.converged or abs(h) <= MIN_STEP:
                break
            h *= 0.5
            solver.reset_preconditioner()
        if not info.converged:
            ok = False
        if first is not None and tn == t1:
            rate = solver.tangent(*_strain_pair(strain_at, tn))
        Xp = place(tn, Xn)
        t, X = tn, keep_branch(Xp.copy(), tn)
        if rate is not None:  # a piece turned by keep_branch turns its rate with it
            rate[np.any(X[:, 1:] != Xp[:, 1:], axis=1), 1:] *= -1.0
        history.append((t, X))
        del history[:-3]
        substeps += 1
    if not ok:
        warnings.append(f"frame at t = {t1:.4g} did not fully converge (energy {info.energy:.3g})")
    out = dict(iterations=total_it, energy=info.energy, converged=ok, substeps=substeps,
               min_volume_ratio=info.min_volume_ratio)
    if first is not None:
        out["rate"] = rate
    return X, out
