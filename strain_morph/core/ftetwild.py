"""Running fTetWild (pytetwild): in a child process that can be cancelled, with progress.

pytetwild holds Python's GIL for its whole call, so by default it runs in a child process (the same
interpreter, the same ``sys.path``) that is polled: the caller stays responsive, ``progress`` is
reported while waiting (the stage is read from fTetWild's console output) and ``cancel`` kills the
child at once; the child runs ``CHILD_NICENESS`` below its caller (POSIX), so the caller's
threads (a UI's main thread) come first. Where no child process can be started, or it cannot
import pytetwild, fTetWild runs in this process instead, with a warning (it then cannot be
cancelled mid-way).

The callables shared by the functions here: ``report(fraction, message)`` shows progress,
``cancel`` is a ``threading.Event`` (or None), ``say(message)`` passes a warning to the caller.
``params`` are the keyword arguments of ``pytetwild.tetrahedralize``.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from .errors import Cancelled, MorphError
from .parallel import child_flags, python_executable

__all__ = ["run_ftetwild", "run_in_process", "run_child", "expected_seconds", "require_pytetwild"]

_POLL_SECONDS = 0.05
#: Niceness the fTetWild child adds to its own (POSIX): the caller's threads come first.
CHILD_NICENESS = 5
_PROGRESS_SECONDS = 0.25

# Run by the child process: only numpy and pytetwild, no import of this package (which Blender
# imports under a name like ``bl_ext.<repo>.strain_morph`` that a plain interpreter cannot import).
_CHILD_CODE = r"""
import json, os, sys
import numpy as np
src, dst, params = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
try:  # below the caller (a UI's main thread): fTetWild's threads would take every core
    os.nice(int(sys.argv[4]))
except (AttributeError, OSError, IndexError, ValueError):
    pass
try:
    import pytetwild
except ImportError as exc:
    sys.stderr.write("IMPORT-ERROR: %s\n" % exc)
    sys.exit(3)
try:
    import ctypes
    libc = ctypes.CDLL(None)
    # line-buffer C stdio so that fTetWild's stage lines reach the parent's progress display
    # promptly (glibc; elsewhere progress is only coarser)
    libc.setvbuf(ctypes.c_void_p.in_dll(libc, "stdout"), None, 1, 0)
    # Linux: die with the parent (PR_SET_PDEATHSIG = 1, SIGKILL = 9) if it is killed outright
    if sys.platform.startswith("linux"):
        libc.prctl(1, 9, 0, 0, 0)
except (OSError, AttributeError, ValueError, TypeError):
    pass
data = np.load(src)
v, t = pytetwild.tetrahedralize(data["points"], data["faces"].astype(np.int32), **params)
tmp = dst + ".part.npz"
np.savez(tmp, points=np.asarray(v, dtype=np.float64), tets=np.asarray(t, dtype=np.int64))
import os
os.replace(tmp, dst)
"""


class _LogProgress:
    """Follows fTetWild's console output (written to a file by the child) to tell its stage.

    Stages: surface insertion, optimization passes (at most ``num_opt_iter``, usually fewer:
    it stops once the element quality is good enough), postprocessing."""

    def __init__(self, path):
        self.path = path
        self.offset = 0
        self.partial = ""
        self.stage = "starting"
        self.passes = 0

    def update(self):
        try:
            with open(self.path, "rb") as fh:
                fh.seek(self.offset)
                chunk = fh.read()
        except OSError:
            return
        self.offset += len(chunk)
        lines = (self.partial + chunk.decode("utf-8", "replace")).split("\n")
        self.partial = lines.pop()
        for line in lines:
            if "Starting tetrahedralization" in line:
                self.stage = "inserting the surface"
            elif line.startswith("initializing"):
                self.stage = "improving the tets"
            elif "//////////////// pass" in line:
                self.passes += 1
            elif "postprocessing" in line:
                self.stage = "finishing"

    def fraction(self, elapsed, expected):
        """Progress in [0.05, 0.95]: by stage, moving with time inside a stage."""
        creep = 1.0 - np.exp(-elapsed / expected)
        if self.stage == "finishing":
            return 0.92
        if self.stage == "improving the tets":
            k = self.passes
            return 0.25 + 0.65 * (k + creep) / (k + creep + 3.0)
        return 0.05 + 0.2 * creep

    def message(self, elapsed):
        text = self.stage
        if self.stage == "improving the tets" and self.passes:
            text += f", pass {self.passes}"
        return f"tetrahedralization: {text} ({elapsed:.0f} s)"


def run_ftetwild(points, faces, params, report, cancel, say, *, in_process=False, expected=10.0):
    """fTetWild's tet mesh of a surface.

    points : (n, 3) float64; faces : (f, 3) int; ``expected`` : a rough duration in seconds
    (:func:`expected_seconds`), only used to shape the progress. In a child process unless
    ``in_process``. Returns its raw output: points (p, 3), tets (m, 4), not cleaned (their
    orientation, degenerate tets and unused points as fTetWild left them).
    """
    if in_process:
        return run_in_process(points, faces, params, report, cancel)
    return run_child(points, faces, params, report, cancel, expected, say)


def require_pytetwild():
    """MorphError saying how to install pytetwild, unless it is installed."""
    if importlib.util.find_spec("pytetwild") is None:
        raise MorphError("pytetwild (fTetWild) is not installed; install it with "
                         "'pip install \"pytetwild>=0.2.3,<0.3\"'")


def run_in_process(points, faces, params, report, cancel):
    """fTetWild in this process: holds the GIL for the whole call, ``cancel`` is only checked
    after it. Same arguments and result as :func:`run_ftetwild`."""
    require_pytetwild()
    try:
        import pytetwild
    except ImportError as exc:  # present but its compiled part does not load (e.g. macOS < 15)
        raise MorphError(f"pytetwild (fTetWild) is installed but cannot be loaded on this system "
                         f"({exc}); it needs Linux x86-64, Windows x86-64 or macOS 15+ on Apple "
                         "silicon") from None

    report(0.05, "tetrahedralization: running fTetWild (in process)")
    # fTetWild writes a debug file (__tracked_surface.stl) into the working directory: run it
    # from a temporary one (the call holds the GIL, so no Python thread sees the change)
    with tempfile.TemporaryDirectory(prefix="strain_morph_tet_") as tmp:
        old = os.getcwd()
        os.chdir(tmp)
        try:
            v, t = pytetwild.tetrahedralize(points, faces.astype(np.int32), **params)
        except (RuntimeError, ValueError) as exc:
            raise MorphError(f"fTetWild failed on this mesh: {exc}") from None
        finally:
            os.chdir(old)
    if cancel is not None and cancel.is_set():
        raise Cancelled()
    return v, t


def expected_seconds(n_faces, resolution):
    """Rough duration estimate, only used to shape the progress bar."""
    return 2.0 + 0.6e-3 * n_faces + 0.03 * resolution ** 2


def run_child(points, faces, params, report, cancel, expected, say):
    """fTetWild in a child process, polled: progress while waiting, ``cancel`` kills it.

    Falls back to :func:`run_in_process` (telling ``say``) when no child can be started or it
    cannot import pytetwild; a child that fails or crashes is a MorphError with its last line.
    Same arguments and result as :func:`run_ftetwild`.
    """
    require_pytetwild()
    with tempfile.TemporaryDirectory(prefix="strain_morph_tet_") as tmp:
        src = os.path.join(tmp, "input.npz")
        dst = os.path.join(tmp, "output.npz")
        log = os.path.join(tmp, "log.txt")
        err = os.path.join(tmp, "stderr.txt")
        np.savez(src, points=points, faces=faces)
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
        child_params = dict(params, quiet=False, loglevel=6)   # stage lines for the progress
        python = python_executable()
        if python is None:
            say(f"sys.executable ({sys.executable}) is not a Python interpreter; "
                "running fTetWild in this process (it cannot be cancelled mid-way)")
            return run_in_process(points, faces, params, report, cancel)
        follow = _LogProgress(log)
        with open(log, "wb") as logf, open(err, "wb") as errf:
            try:
                proc = subprocess.Popen(
                    [python, "-c", _CHILD_CODE, src, dst, json.dumps(child_params),
                     str(CHILD_NICENESS)],
                    stdin=subprocess.DEVNULL, stdout=logf, stderr=errf, env=env,
                    cwd=tmp,   # fTetWild drops debug files (__tracked_surface.stl) in its cwd
                    creationflags=child_flags())
            except OSError as exc:
                say(f"could not start a child process for fTetWild ({exc}); "
                    "running it in this process (it cannot be cancelled mid-way)")
                return run_in_process(points, faces, params, report, cancel)
            try:
                start = time.monotonic()
                last = -1.0
                shown = 0.0
                while proc.poll() is None:
                    if cancel is not None and cancel.is_set():
                        proc.kill()
                        proc.wait()
                        raise Cancelled()
                    now = time.monotonic()
                    if now - last >= _PROGRESS_SECONDS:
                        elapsed = now - start
                        follow.update()
                        frac = max(follow.fraction(elapsed, expected), shown)
                        shown = frac
                        report(frac, follow.message(elapsed))
                        last = now
                    time.sleep(_POLL_SECONDS)
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
        with open(err, "rb") as errf:
            text = errf.read().decode("utf-8", "replace")
        if proc.returncode == 3 and "IMPORT-ERROR" in text:
            say("the child process could not import pytetwild; running fTetWild in "
                "this process (it cannot be cancelled mid-way)")
            return run_in_process(points, faces, params, report, cancel)
        if proc.returncode != 0 or not os.path.exists(dst):
            lines = [ln for ln in text.strip().splitlines() if ln.strip()]
            if lines:
                detail = lines[-1]
            elif proc.returncode < 0:
                detail = f"it crashed with signal {-proc.returncode}"
            else:
                detail = f"exit code {proc.returncode}"
            raise MorphError(f"fTetWild failed on this mesh ({detail}); try another resolution "
                             "or clean up the mesh")
        with np.load(dst) as data:
            return data["points"], data["tets"]
