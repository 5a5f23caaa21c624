"""Anderson acceleration of a fixed-point iteration x <- g(x).

Local/global iterations (as-rigid-as-possible fits) converge linearly, slowly where the
shape is soft. Anderson's mixing (type II, Walker and Ni 2011; for local/global solvers Peng
et al. 2018, "Anderson acceleration for geometry optimization and physics simulation") takes
as the next iterate the combination of the last ``window`` images g_j that makes the matching
combination of residuals f_j = g_j - x_j smallest::

    gamma = argmin | f_k - dF gamma |,   x_k+1 = g_k - dG gamma

(dF, dG the differences of consecutive residuals and images). The caller keeps the energy
monotone: where the mixed iterate does not lower the energy, it takes the plain image g_k
instead and calls :meth:`Anderson.reset`, which is what Peng et al. prove convergent for
local/global solvers. The fixed points are those of g: the iteration ends where it would have
ended, in fewer steps.
"""

import numpy as np

__all__ = ["Anderson"]


class Anderson:
    """Anderson mixing over the last ``window`` steps (the module docstring).

    window : int, the number of residual differences kept (0: the plain iteration).
    """

    def __init__(self, window=5):
        self.window = int(window)
        self.reset()

    def reset(self):
        """Forget the history: the next :meth:`step` returns the plain image."""
        self._last = None            # (f, g) of the step before
        self._dF, self._dG = [], []

    def step(self, x, g):
        """The next iterate (same shape as ``x``) from the iterate ``x`` and its image
        ``g = g(x)``; the plain image while there is no history."""
        if self.window < 1:
            return g
        f = (g - x).ravel()
        gf = g.ravel()
        if self._last is not None:
            self._dF.append(f - self._last[0])
            self._dG.append(gf - self._last[1])
            del self._dF[:-self.window], self._dG[:-self.window]
        self._last = (f, gf.copy())
        if not self._dF:
            return g
        dF = np.stack(self._dF, axis=1)                     # (size, j)
        gamma = np.linalg.lstsq(dF, f, rcond=None)[0]
        return (gf - np.stack(self._dG, axis=1) @ gamma).reshape(g.shape)
