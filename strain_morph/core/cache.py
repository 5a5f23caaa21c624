"""One content-addressed cache for every stage whose result is worth keeping.

A key is the SHA-256 of a tag, a version, a frozen settings object (a dataclass:
its ``repr`` names every field and value, so a key cannot miss a parameter) and
the input arrays (dtype, shape and bytes). Entries are ``.npz`` files written
atomically, so several processes can share one directory. A file that cannot be
read is a miss; a directory that cannot be written is not an error. Either is
recorded in ``warnings`` for the caller's result, never raised or printed.

The directory: the ``cache_dir`` argument, else ``$STRAIN_MORPH_CACHE``, else
``~/.cache/strain_morph``.
"""

import dataclasses
import hashlib
import os
import tempfile
from pathlib import Path

import numpy as np


def default_cache_dir() -> Path:
    """``$STRAIN_MORPH_CACHE`` if set, else ``~/.cache/strain_morph``."""
    env = os.environ.get("STRAIN_MORPH_CACHE")
    if env:
        return Path(env).expanduser()
    return Path.home() / ".cache" / "strain_morph"


class ContentCache:
    """Cache entries in ``directory`` (default :func:`default_cache_dir`).

    warnings : list of str, what went wrong reading or writing (each said once).
    """

    def __init__(self, directory=None):
        self.dir = Path(directory).expanduser() if directory is not None else default_cache_dir()
        self.warnings = []

    @staticmethod
    def key(tag, version, settings, *arrays):
        """Entry name for ``tag`` from ``version``, frozen ``settings`` and input arrays."""
        if settings is not None and not (dataclasses.is_dataclass(settings)
                                         and settings.__dataclass_params__.frozen):
            raise TypeError("cache settings must be a frozen dataclass")
        h = hashlib.sha256(f"strain_morph-{tag}-v{version}|{settings!r}|".encode())
        for a in arrays:
            a = np.ascontiguousarray(a)
            h.update(f"{a.dtype.str}{a.shape}|".encode())
            h.update(a.tobytes())
        return f"{tag}-{h.hexdigest()}"

    def _warn(self, message):
        if message not in self.warnings:
            self.warnings.append(message)

    def load(self, key, names):
        """Dict of the arrays ``names`` stored under ``key``, or None (a miss)."""
        path = self.dir / f"{key}.npz"
        if not path.is_file():
            return None
        try:
            with np.load(path) as data:
                return {n: np.array(data[n]) for n in names}
        except (OSError, ValueError, KeyError, EOFError) as exc:
            self._warn(f"ignored an unreadable cache file {path} ({exc})")
            return None

    def save(self, key, **arrays):
        """Store ``arrays`` under ``key`` (atomically; a failure is a warning)."""
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.dir, prefix=f"{key}.", suffix=".part")
            try:
                with os.fdopen(fd, "wb") as f:
                    np.savez(f, **arrays)
                os.replace(tmp, self.dir / f"{key}.npz")
            except BaseException:
                if os.path.exists(tmp):
                    os.unlink(tmp)
                raise
        except OSError as exc:
            self._warn(f"could not write the cache in {self.dir} ({exc}); results are not kept")
