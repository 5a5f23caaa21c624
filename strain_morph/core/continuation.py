"""Path following in t: the positions of eq. (5)-(8) from frame to frame, warm started.

The paper solves each intermediate shape by Newton's method starting from the previous one
(5.3). Here the march runs on a fixed grid of times, t = j * grid_step from the source (both
directions, the key times added as grid points where W = 0 has its exact minimiser), halving a
step whose Newton solve fails. With path tangents (``StrainSolver.predictor == "tangent"``)
every grid point also gets dX/dt, the derivative of the minimiser of W with respect to t
(:meth:`StrainSolver.tangent`); the next grid point starts from the cubic Hermite
extrapolation of the last two, and a requested time between two grid points is their cubic
Hermite interpolation where the path is smooth there, and is solved from that interpolation
elsewhere. With ``predictor == "secant"`` every point, on the grid or between, starts from
the quadratic (or linear) extrapolation of the solutions before it. Either way a frame
depends on its own time only, never on which other times were requested.

:func:`march` is the entry point; the strain at t, the placement of vertices in no tetrahedron
and the branch of the canonical frame are plugged in by :func:`.pipeline.morph_keys`.
"""

import numpy as np

from .errors import MorphError
from .strain import det3

#: Spacing of the continuation grid (a long first step from the source can land in another
#: local minimum than the path through many frames); the solver's ``grid_step`` (this by default;
#: a preview takes a coarser one).
MAX_STEP = 1.0 / 24
#: Smallest sub-step, as a fraction of the grid step, before a frame is accepted unconverged
#: (with a warning): at most three halvings, which bounds the time a hard frame can take.
MIN_FRACTION = 1.0 / 8
#: A frame between two grid points is their Hermite interpolation when the path is smooth
#: there: when the Hermite extrapolation that predicted the later point missed it by at most
#: this fraction of the diagonal. The interpolation error is about 1/64 of that miss (the
#: h^4 terms of cubic Hermite interpolation half way and extrapolation one step ahead): 2.5e-6
#: of the diagonal, against the 1e-4 a frame may move. (A bent and twisted bar, 80 frames: 75
#: interpolated, all within 5e-7 of the diagonal of a strict solve.)
SMOOTH_MISS = 1.6e-4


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

    The continuation runs on a fixed grid from the source, t = sign * j * solver.grid_step together
    with the key times; a requested time between two grid points is computed from the grid
    around it (see the module docstring) without entering the march, so every frame depends
    on its own time only, never on which other times were requested.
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

    def grid(sign, reach):
        """Grid times (0 first) moving away from 0 in direction ``sign`` up to past ``reach``."""
        pts = [sign * j * step for j in range(int(np.ceil(reach / step)) + 2)]
        keys = [s for s in exact if s * sign > 0]
        for s in keys:  # a grid point on a key is that key
            pts = [s if abs(g - s) < 1e-12 else g for g in pts]
        return np.array(sorted(set(pts) | set(keys), key=lambda g: sign * g))

    tangents = solver.predictor == "tangent"

    def run(order, sign):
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
        grid_info = exact_info(rest_c)
        j, pending, prev_i = 0, 0, None
        for i in order:
            t = float(times[i])
            if prev_i is not None and t == times[prev_i]:  # a repeated time
                out[i], stats[i] = out[prev_i], dict(stats[prev_i])
                report(i, stats[i])
                continue
            near = int(np.argmin(np.abs(G - t)))
            on_grid = abs(t - G[near]) < 1e-9 * step
            last = near if on_grid else int(np.sum(sign * G < sign * t)) - 1
            # the grid up to the last point at or before t; with tangents the next one too
            while j < (last if on_grid or not tangents else last + 1):
                j += 1
                grid_info = grid_point(float(G[j]), history, path, j)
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

    run([i for i in range(k) if times[i] >= 0], 1.0)
    run([i for i in range(k - 1, -1, -1) if times[i] < 0], -1.0)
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
        if abs(h) > solver.grid_step:
            h = np.sign(h) * solver.grid_step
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
