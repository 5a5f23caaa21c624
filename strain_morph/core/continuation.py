"""Path following in t: the positions of eq. (5)-(8) from frame to frame, warm started.

The paper solves each intermediate shape by Newton's method starting from the previous one
(5.3). Here the march runs on a grid of times from the source (both directions, the key times
grid points where W = 0 has its exact minimiser), halving a step whose Newton solve fails.
With path tangents (``StrainSolver.predictor == "tangent"``) every grid point also gets dX/dt,
the derivative of the minimiser of W with respect to t (:meth:`StrainSolver.tangent`); the
next grid point starts from the cubic Hermite extrapolation of the last two, and a requested
time between two grid points is their cubic Hermite interpolation where the path is smooth
there, and is solved from that interpolation elsewhere. How far that extrapolation missed
the point it predicted measures the path's fourth derivative, hence the error of the
interpolation between the points (:func:`interpolation_error`), and sets the next step
(:func:`next_step`): ``grid_step`` at first and never less, up to ``max_step`` where the path
is smooth and every Newton step gets a fresh LU. With ``predictor == "secant"`` the grid is
t = j * grid_step and every point, on the grid or between, starts from the quadratic (or
linear) extrapolation of the solutions before it. Either way the grid depends on the path and
the mesh alone, so a frame depends on its own time only, never on which other times were
requested.

:func:`march` is the entry point; the strain at t, the placement of vertices in no tetrahedron
and the branch of the canonical frame are plugged in by :func:`.pipeline.morph_keys`.
"""

import numpy as np

from .errors import MorphError
from .strain import det3

#: The first steps of the continuation grid and its smallest (a long first step from the
#: source can land in another local minimum than the path through many frames): the solver's
#: ``grid_step`` (this by default; a preview takes a coarser one).
MAX_STEP = 1.0 / 24
#: Smallest sub-step, as a fraction of the grid step, before a frame is accepted unconverged
#: (with a warning): at most three halvings, so a grid step costs at most 1 / MIN_FRACTION
#: sub-steps.
MIN_FRACTION = 1.0 / 8
#: A frame between two grid points is their Hermite interpolation when the path is smooth
#: there: when the interpolation error estimated from the miss of the Hermite extrapolation
#: that predicted the later point (:func:`interpolation_error`) is at most this fraction of
#: the diagonal, against the 1e-4 a frame may move.
SMOOTH_ERROR = 2.5e-6
#: The step after a grid point aims at this fraction of ``SMOOTH_ERROR``, and is at most
#: ``STEP_CHANGE`` times larger or smaller than the step before.
STEP_AIM = 0.5
STEP_CHANGE = 2.0
#: A key the path's extrapolation misses by more than this fraction of the diagonal, and by
#: more than the path moved in the grid step before, is not on the path's branch: the minimisers
#: the march follows lead elsewhere (W stays above 0 there), and the frames reach the key by a
#: jump, which a warning reports. A smooth path misses by a fraction of its steps (the steps'
#: fourth power against their first).
KEY_MISS = 1e-2


def interpolation_error(miss, h_before, h):
    """The largest error of the cubic Hermite interpolation between two grid points (of the
    diagonal), from ``miss``: how far the Hermite extrapolation of the two grid points before
    them (``h_before`` apart) missed the later one, a step ``h`` ahead.

    Both are the path's fourth derivative times powers of the steps: at t0 + s * h_before the
    error of the cubic of [t0, t1] is X''''/24 s^2 (s - 1)^2 h_before^4, so the miss has
    s = 1 + h / h_before, and the error half way through the step h is X''''/384 h^4: the
    miss times (s - 1)^2 / (16 s^2), 1/64 for equal steps.
    """
    s = 1.0 + h / h_before
    return miss * (s - 1.0) ** 2 / (16.0 * s * s)


def next_step(error, h, smallest, largest):
    """The step after a grid point whose interpolation error (:func:`interpolation_error`)
    over the step h before it was ``error``: the one whose error (as h^4) is ``STEP_AIM`` of
    ``SMOOTH_ERROR``, at most ``STEP_CHANGE`` times larger or smaller than h, within
    [smallest, largest]."""
    factor = STEP_CHANGE if error <= 0.0 else (STEP_AIM * SMOOTH_ERROR / error) ** 0.25
    return min(max(h * min(max(factor, 1.0 / STEP_CHANGE), STEP_CHANGE), smallest), largest)


def march(solver, times, exact, strain_at, place, keep_branch, cancel, warnings, progress,
          on_frame=None):
    """Canonical positions (k, n, 3) and stats at ``times`` by continuation from t = 0.

    solver : :class:`~.solver.StrainSolver` on the canonical rest shape; times : (k,) sorted;
    exact : {time: canonical positions} known exactly (the keys, 0 among them): grid points
    where W = 0 has its exact minimiser; strain_at(t) -> (m, 6) target strain (raises
    MorphError where undefined); place(t, X) -> X with the vertices in no tetrahedron put
    at t; keep_branch(X, t) -> X on the branch of the canonical frame (C at y > 0);
    cancel : threading.Event or None; warnings : list appended to; progress :
    callable(fraction, message) or None, called once per requested time; on_frame(i, X) (or
    None) is called with ``out[i]`` as soon as it is final.

    The continuation runs on a grid from the source set by the path alone (the module
    docstring), through the key times; a requested time between two grid points is computed
    from the grid around it without entering the march, so every frame depends on its own
    time only, never on which other times were requested.
    Returns (out (k, n, 3), stats: k dicts as in ``MorphResult.stats``).
    """
    rest_c = exact[0.0]
    step = solver.grid_step
    k = len(times)
    out = np.empty((k,) + rest_c.shape)
    stats = [None] * k
    done = [0]

    factored = [solver.factorizations]

    def report(i, info):
        if on_frame is not None:
            on_frame(i, out[i])
        info["factorizations"] = solver.factorizations - factored[0]
        factored[0] = solver.factorizations
        done[0] += 1
        if progress is not None:
            progress(done[0] / k, f"solved t = {times[i]:.3g} ({done[0]} of {k} solver times, "
                                  f"{info['iterations']} Newton iterations)")

    tangents = solver.predictor == "tangent"

    def largest():
        """The longest step: ``max_step`` where each Newton step gets a fresh LU; with reused
        factors a longer step costs more Krylov iterations and factorizations per grid point
        than it saves (a 19k-vertex twisted rod: 1.6 factorizations per grid point instead of
        1, more Newton iterations in all), so the grid stays at ``step`` there."""
        return solver.max_step if solver.direct else step

    tol = 1e-9 * step

    def fixed_grid(sign, reach):
        """Grid times (0 first) moving away from 0 in direction ``sign`` up to past ``reach``:
        t = sign * j * step and the key times."""
        pts = [sign * j * step for j in range(int(np.ceil(reach / step)) + 2)]
        keys = [s for s in exact if s * sign > 0]
        for s in keys:  # a grid point on a key is that key
            pts = [s if abs(g - s) < 1e-12 else g for g in pts]
        return sorted(set(pts) | set(keys), key=lambda g: sign * g)

    def next_time(G, path, sign):
        """The grid point after the last of G: a step set by the path so far
        (:func:`next_step`; ``step`` for the first two, the halved step after a grid point
        that needed sub-steps), ending on the next key when it reaches it and halving what is
        left before a key when less than a step would be."""
        j = len(G) - 1
        h = step
        if j >= 2:
            h_before = abs(G[j] - G[j - 1])
            error, substeps = path[j][3], path[j][4]
            h = (max(step, 0.5 * h_before) if substeps > 1 or not np.isfinite(error)
                 else next_step(error, h_before, step, largest()))
        g = G[j] + sign * h
        ahead = [s for s in exact if sign * (s - G[j]) > tol]
        if ahead:
            key = min(ahead, key=lambda s: sign * s)
            if sign * (g - key) >= -tol:
                g = key
            elif sign * (key - g) < h:
                g = G[j] + 0.5 * (key - G[j])
        return g

    def run(order, sign):
        """Solve the times in ``order`` (moving away from t = 0 in direction ``sign``).

        With path tangents (``solver.predictor == "tangent"``) every grid point also gets
        its rate dX/dt: the next grid point starts from the cubic Hermite extrapolation of
        the last two, and a time between two grid points is their Hermite interpolation
        where the interpolation error estimated from that extrapolation's miss is at most
        ``SMOOTH_ERROR`` of the diagonal, and is solved from the interpolation otherwise.
        """
        if not order:
            return
        fixed = None if tangents else fixed_grid(sign, max(abs(float(times[i])) for i in order))
        G = [0.0]  # the grid times solved so far
        history = [(0.0, rest_c)]  # (time, canonical positions) of the grid solved so far
        # grid point j: (time, positions, rate dX/dt, interpolation error before it, sub-steps)
        path = ({0: (0.0, rest_c, _rate(solver, strain_at, 0.0, rest_c), np.inf, 0)} if tangents
                else {})
        grid_info = exact_info(rest_c)
        pending, prev_i = 0, None
        for i in order:
            t = float(times[i])
            if prev_i is not None and t == times[prev_i]:  # a repeated time
                out[i], stats[i] = out[prev_i], dict(stats[prev_i])
                report(i, stats[i])
                continue
            # the grid up to the last point at or before t; with tangents the next one too
            while sign * G[-1] < sign * t - tol:
                g = next_time(G, path, sign) if tangents else fixed[len(G)]
                if not tangents and sign * g > sign * t + tol:
                    break
                G.append(g)
                grid_info = grid_point(g, history, path, len(G) - 1)
                pending += grid_info["iterations"]
            on_grid = abs(G[-1] - t) < tol
            last = len(G) - 1 if on_grid or not tangents else len(G) - 2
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

    def exact_info(X):
        return dict(iterations=0, energy=0.0, converged=True, substeps=0,
                    min_volume_ratio=float(solver.volume_ratios(X).min()))

    def grid_point(g, history, path, j):
        """Solve grid point j, time ``g``, from ``history`` and append it (exact at the keys)."""
        if tangents:  # the cubic Hermite extrapolation of the last two grid points
            guess = place(g, _hermite(path[j - 2], path[j - 1], g) if j >= 2 else
                          path[j - 1][1] + (g - path[j - 1][0]) * path[j - 1][2])
        if g in exact:  # W = 0 at the canonical key: the exact minimiser
            X = exact[g]
            info = exact_info(X)
            if tangents and j >= 2:
                _check_key(g, np.abs(X - guess).max() / solver.L,
                           np.abs(path[j - 1][1] - path[j - 2][1]).max() / solver.L, warnings)
            elif not tangents and len(history) >= 2:
                _check_key(g, np.abs(X - _extrapolate(history, g)[0]).max() / solver.L,
                           np.abs(history[-1][1] - history[-2][1]).max() / solver.L, warnings)
            history.append((g, X))
            del history[:-3]
            if tangents:
                rate = _rate(solver, strain_at, g, X)
        elif not tangents:
            info = _advance(solver, strain_at, history, g, place, keep_branch, cancel, warnings)[1]
        else:
            X, info = _advance(solver, strain_at, history, g, place, keep_branch, cancel,
                               warnings, first=guess, longest=abs(g - history[-1][0]))
            rate = info.pop("rate")
        if tangents:  # a linear first guess says nothing about the h^4 terms
            error = np.inf
            if j >= 2:
                miss = np.abs(X - guess).max() / solver.L
                error = interpolation_error(miss, abs(path[j - 1][0] - path[j - 2][0]),
                                            abs(g - path[j - 1][0]))
            path[j] = (g, X, rate, error, info["substeps"])
            path.pop(j - 4, None)
        return info

    run([i for i in range(k) if times[i] >= 0], 1.0)
    run([i for i in range(k - 1, -1, -1) if times[i] < 0], -1.0)
    return out, stats


def _check_key(t, miss, step, warnings):
    """Warn when the path's extrapolation to the key at t missed it by ``miss`` (of the
    diagonal) more than ``KEY_MISS`` and more than the path moved in its last ``step`` (of the
    diagonal): a smooth path that turns fast misses by a fraction of its steps, a jump to
    another shape by more than one."""
    if miss > max(KEY_MISS, step):
        warnings.append(
            f"the frames reach the key at t = {t:.4g} by a jump of {100 * miss:.0f}% of the "
            "shape's size: the interpolated strain has another shape there (a part bent or "
            "folded the other way), which the frames before the key follow; a key in between "
            "(a sequence through a shape half way) gives the morph a shape to pass through")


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

    Their cubic Hermite interpolation where the path is smooth (the later point's estimated
    interpolation error, see ``SMOOTH_ERROR``); otherwise solved from that interpolation (or
    from the grid before t
    when the interpolation inverts a tetrahedron). The solver's reused factors are put back
    afterwards, so the grid march does not depend on the times asked in between.
    Returns (X, stats dict).
    """
    guess = place(t, _hermite(points[-2], points[-1], t))
    F, _, W = solver.energy_terms(guess, strain_at(t))
    ratio = float(det3(F).min())
    if points[-1][3] <= SMOOTH_ERROR and ratio > 0.0:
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


def _advance(solver, strain_at, history, t1, place, keep_branch, cancel, warnings, first=None,
             longest=None):
    """Continuation from the last solution in ``history`` to t1 with sub-steps.

    history : list of (time, positions) already solved on this march, oldest
    first; the predictor extrapolates from its last three entries, and
    sub-step solutions are appended to it. A sub-step whose solve fails is halved (down
    to ``MIN_FRACTION`` of the grid step), and the one after a sub-step that converged is
    twice as long, so a hard stretch of the path costs about one failed solve per sub-step.
    first : a better start for a full
    step to t1 (the path tangents' prediction); with it, the stats also carry
    "rate", dX/dt at t1 (:meth:`StrainSolver.tangent`). longest : the longest sub-step
    (``solver.grid_step`` by default). Returns (X, stats dict).
    """
    total_it, substeps, ok = 0, 0, True
    info = None
    rate = None
    t, X = history[-1]
    longest = solver.grid_step if longest is None else max(longest, solver.grid_step)
    size = longest  # the sub-step: halved where a solve fails, doubled after one converges
    while t != t1:
        h = np.sign(t1 - t) * min(size, abs(t1 - t))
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
            if info.converged or abs(h) <= MIN_FRACTION * solver.grid_step:
                break
            h *= 0.5
            solver.reset_preconditioner()
        size = min(2.0 * abs(h), longest)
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
