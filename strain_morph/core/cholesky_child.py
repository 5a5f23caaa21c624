"""CHOLMOD's factorizations and solves in a child process that holds the factors.

cvxopt holds Python's lock while CHOLMOD factors and solves, so a large factorization in this
process stops every other thread for its whole length (the 19k rod's: about a second). In a
child process the work runs on its own core while this process waits on a pipe, which frees
the lock: an interface keeps redrawing, and this process's other threads (the map back of a
surface morph) keep working. Each request sends what changed (the matrix's values, a
right-hand side) and costs about a millisecond more than the work itself, so this is for the
large factorizations only.

The child runs the same interpreter with the same ``sys.path`` (:func:`.parallel.python_executable`, no console window)
and imports numpy and cvxopt only, not this package (Blender imports it under a name a plain
interpreter cannot). It analyses the pattern once (with the caller's fill-reducing order,
weighed against CHOLMOD's own), keeps each numeric factor under a key until it is released,
and exits when its input closes: when :class:`CholeskyProcess` is collected, or when this
process ends (on Linux also when it is killed).
"""

import os
import struct
import subprocess
import sys
import threading
import weakref

import numpy as np

from .parallel import child_flags, python_executable

__all__ = ["CholeskyProcess", "ChildFailed"]

_CHILD_CODE = r"""
import struct, sys
import numpy as np
try:  # Linux: die with the parent (PR_SET_PDEATHSIG = 1, SIGKILL = 9)
    import ctypes
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None).prctl(1, 9, 0, 0, 0)
except (OSError, AttributeError, ValueError, TypeError):
    pass
inp, out = sys.stdin.buffer, sys.stdout.buffer


def reply(status, payload=b""):
    out.write(status + struct.pack("<q", len(payload)))
    out.write(payload)
    out.flush()


def read(size):
    buf = bytearray(size)
    view, got = memoryview(buf), 0
    while got < size:
        k = inp.readinto(view[got:])
        if not k:
            sys.exit(0)
        got += k
    return buf


try:
    from cvxopt import cholmod, matrix, spmatrix
except ImportError as exc:
    reply(b"e", str(exc).encode())
    sys.exit(3)
cholmod.options["supernodal"] = 2
reply(b"k")
A = order = None
free, factors = [], {}
while True:
    head = inp.read(17)
    if len(head) < 17:
        break
    cmd = head[:1]
    key, size = struct.unpack("<qq", head[1:])
    body = read(size)
    if cmd == b"p":  # the pattern: n, nnz, whether an order follows; rows, cols, order
        n, nnz, has_order = struct.unpack("<qqq", body[:24])
        ints = np.frombuffer(body, np.int64, offset=24)
        A = spmatrix(matrix(np.ones(nnz)), matrix(ints[:nnz].astype(int)),
                     matrix(ints[nnz:2 * nnz].astype(int)), (n, n))
        order = matrix(ints[2 * nnz:].astype(int)) if has_order else None
        free, factors = [], {}
        reply(b"k")
    elif cmd == b"f":  # factor the values (the lower triangle's, in the pattern's order)
        A.V = matrix(np.frombuffer(body, np.float64))
        if free:
            F = free.pop()
        else:
            F = cholmod.symbolic(A) if order is None else cholmod.symbolic(A, p=order)
        try:
            cholmod.numeric(A, F)
        except ArithmeticError as exc:
            free.append(F)
            reply(b"e", str(exc).encode())
            continue
        factors[key] = F
        reply(b"k")
    elif cmd == b"s":  # solve with a factor: k columns, then b (n, k) in C order
        (k,) = struct.unpack("<q", body[:8])
        b = np.frombuffer(body, np.float64, offset=8).reshape(-1, k)
        X = matrix(np.array(b, order="F"))
        try:
            cholmod.solve(factors[key], X)
        except ArithmeticError as exc:
            reply(b"e", str(exc).encode())
            continue
        reply(b"k", np.ascontiguousarray(np.array(X).reshape(-1, k)).tobytes())
    elif cmd == b"r":  # release a factor: its storage goes to the next factorization
        free.append(factors.pop(key))
"""


class ChildFailed(RuntimeError):
    """The child process could not be started, could not import cvxopt, or is gone."""


class CholeskyProcess:
    """A child process with the symbolic analysis of one lower-triangular pattern.

    rows, cols : (nnz,) int, the lower triangle's entries of an (n, n) matrix in CHOLMOD's
    column-major order; order : (n,) int or None, a fill-reducing order to weigh against
    CHOLMOD's own. Raises :class:`ChildFailed` when no child can run CHOLMOD.
    """

    def __init__(self, rows, cols, n, order=None):
        python = python_executable()
        if python is None:
            raise ChildFailed(f"sys.executable ({sys.executable}) is not a Python interpreter")
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
        try:
            self._proc = subprocess.Popen([python, "-c", _CHILD_CODE], stdin=subprocess.PIPE,
                                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                          env=env, bufsize=0, creationflags=child_flags())
        except OSError as exc:
            raise ChildFailed(f"could not start a child process ({exc})") from None
        weakref.finalize(self, _stop, self._proc)
        self._lock = threading.Lock()
        self._keys = 0
        self._released = []  # keys of factors no longer referenced
        self.n = int(n)
        ints = [np.asarray(rows, np.int64), np.asarray(cols, np.int64)]
        if order is not None:
            ints.append(np.asarray(order, np.int64))
        head = struct.pack("<qqq", self.n, len(ints[0]), int(order is not None))
        try:
            self._reply()  # the child's import of cvxopt
            self._request(b"p", 0, head + np.concatenate(ints).tobytes())
        except ArithmeticError as exc:  # the child's own error (no cvxopt there)
            raise ChildFailed(f"the CHOLMOD process could not start ({exc})") from None

    def factor(self, values):
        """Factor the matrix with these lower-triangle values (nnz,); returns its key. Raises
        ArithmeticError (not positive definite) or :class:`ChildFailed`."""
        with self._lock:
            self._keys += 1
            key = self._keys
        self._request(b"f", key, np.ascontiguousarray(values, np.float64).tobytes())
        return key

    def solve(self, key, b):
        """K^-1 b for the factor ``key``; b (n,) or (n, k). Raises ArithmeticError or
        :class:`ChildFailed`."""
        b = np.asarray(b, np.float64)
        k = 1 if b.ndim == 1 else b.shape[1]
        body = struct.pack("<q", k) + np.ascontiguousarray(b.reshape(self.n, k)).tobytes()
        x = np.frombuffer(self._request(b"s", key, body), np.float64)
        return x.reshape(b.shape).copy()

    def release(self, key):
        """Give the storage of the factor ``key`` to the next factorization: sent with the next
        request (a finalizer may call this at any moment, even during a request)."""
        self._released.append(key)

    def _send(self, cmd, key, body):
        # the pipe is unbuffered: a write may take part of the bytes (a signal mid-way)
        try:
            for data in (cmd + struct.pack("<qq", key, len(body)), body):
                view = memoryview(data)
                while len(view):
                    view = view[self._proc.stdin.write(view):]
        except (OSError, ValueError) as exc:
            raise ChildFailed(f"the CHOLMOD process is gone ({exc})") from None

    def _request(self, cmd, key, body):
        with self._lock:
            while self._released:
                self._send(b"r", self._released.pop(), b"")
            self._send(cmd, key, body)
            return self._reply()

    def _reply(self):
        head = self._read(9)
        payload = self._read(struct.unpack("<q", head[1:])[0])
        if head[:1] == b"e":
            message = payload.decode("utf-8", "replace")
            if self._proc.poll() is not None or not message:
                raise ChildFailed(f"the CHOLMOD process failed ({message})")
            raise ArithmeticError(message)
        return payload

    def _read(self, size):
        buf = bytearray(size)
        view, got = memoryview(buf), 0
        while got < size:
            try:
                k = self._proc.stdout.readinto(view[got:])
            except (OSError, ValueError):
                k = 0
            if not k:
                raise ChildFailed("the CHOLMOD process ended")
            got += k
        return buf


def _stop(proc):
    """End the child: its input closes and it exits; killed if it does not."""
    try:
        proc.stdin.close()
    except OSError:
        pass
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    if proc.stdout is not None:
        proc.stdout.close()
