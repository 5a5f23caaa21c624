"""Checks of one wheel file against its entry in ``tools/wheels.lock`` and its target Blender.

A bundled wheel must be the locked file (name and sha256), need nothing at run time but numpy
(Blender ships it), and its numpy and Python specifiers must accept what the Blender versions of
its target ship. Used by ``fetch_wheels.py`` on every download and by ``make extension``.
"""

from __future__ import annotations

import hashlib
import zipfile
from pathlib import Path

try:
    from packaging.requirements import Requirement
    from packaging.specifiers import SpecifierSet
    from packaging.version import Version
except ImportError:  # pip always vendors it
    from pip._vendor.packaging.requirements import Requirement  # type: ignore
    from pip._vendor.packaging.specifiers import SpecifierSet  # type: ignore
    from pip._vendor.packaging.version import Version  # type: ignore

# The bundled wheels may need nothing at run time but these (Blender ships numpy).
ALLOWED_RUNTIME_REQUIREMENTS = {"numpy"}


class WheelError(RuntimeError):
    """A wheel, the lock or a download is not what the extension may bundle."""


def sha256_of(path: Path) -> str:
    """The file's sha256, as hex."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def wheel_metadata(path: Path) -> dict:
    """Read ``Requires-Dist`` and ``Requires-Python`` from a wheel's METADATA.

    Returns ``{"requires": [Requirement, ...] (run-time only, extras dropped),
    "requires_numpy": str, "requires_python": str}``.
    """
    with zipfile.ZipFile(path) as zf:
        names = [n for n in zf.namelist() if n.endswith(".dist-info/METADATA")]
        if len(names) != 1:
            raise WheelError(f"{path.name}: expected one .dist-info/METADATA, found {names}")
        text = zf.read(names[0]).decode("utf-8")
    headers = text.split("\n\n", 1)[0]
    requires = []
    requires_python = ""
    for line in headers.splitlines():
        if line.startswith("Requires-Dist:"):
            req = Requirement(line.split(":", 1)[1].strip())
            if req.marker is not None and "extra" in str(req.marker):
                continue
            requires.append(req)
        elif line.startswith("Requires-Python:"):
            requires_python = line.split(":", 1)[1].strip()
    numpy_specs = [str(r.specifier) for r in requires if r.name.lower() == "numpy"]
    return {
        "requires": requires,
        "requires_numpy": ",".join(numpy_specs),
        "requires_python": requires_python,
    }


def check_numpy_accepts(requires_numpy: str, numpy_versions, what: str) -> None:
    """Raise unless the specifier accepts every numpy version Blender ships."""
    spec = SpecifierSet(requires_numpy)
    rejected = [v for v in numpy_versions if not spec.contains(Version(v), prereleases=True)]
    if rejected:
        raise WheelError(
            f"{what} requires numpy{requires_numpy or ' (any)'}, which rejects the numpy "
            f"{', '.join(rejected)} that Blender ships for it; pin an older version in "
            "tools/fetch_wheels.py TARGETS"
        )


def check_wheel(path: Path, entry: dict, target: dict) -> None:
    """Check one downloaded wheel against its lock entry and its target Blender."""
    if path.name != entry["filename"]:
        raise WheelError(f"pip chose {path.name}, the lock expects {entry['filename']}")
    digest = sha256_of(path)
    if digest != entry["sha256"]:
        raise WheelError(f"{path.name}: sha256 {digest} does not match the lock {entry['sha256']}")
    meta = wheel_metadata(path)
    extra = sorted({r.name.lower() for r in meta["requires"]} - ALLOWED_RUNTIME_REQUIREMENTS)
    if extra:
        raise WheelError(f"{path.name} needs {extra} at run time: bundle them too")
    if meta["requires_numpy"] != entry["requires_numpy"]:
        raise WheelError(
            f"{path.name}: METADATA says numpy{meta['requires_numpy']}, "
            f"the lock says numpy{entry['requires_numpy']}"
        )
    check_numpy_accepts(meta["requires_numpy"], target["numpy"], path.name)
    spec_py = SpecifierSet(meta["requires_python"])
    if not spec_py.contains(Version(target["python"] + ".0")):
        raise WheelError(f"{path.name} requires Python {meta['requires_python']}, not {target['python']}")
