#!/usr/bin/env python3
"""Download exactly the wheels pinned in ``tools/wheels.lock`` into ``./wheels/``.

The extension bundles scipy, pytetwild, threadpoolctl and cvxopt (for its CHOLMOD) as
unmodified PyPI wheels, one per Blender platform and per Python that Blender ships (3.11 for
Blender 4.2-5.0, 3.13 for Blender 5.1 and later; threadpoolctl's one pure-Python wheel serves
all of them).
numpy is never bundled: Blender ships it.

Usage::

    python tools/fetch_wheels.py                # download + verify (make wheels)
    python tools/fetch_wheels.py --verify       # only verify ./wheels/, no network
    python tools/fetch_wheels.py --update-lock  # resolve the pins below again,
                                                # rewrite tools/wheels.lock and the
                                                # `wheels = [...]` of blender_manifest.toml

Every download goes through ``pip download --no-deps --only-binary=:all:
--platform ... --python-version ... --implementation cp --abi ...`` with
``--require-hashes``, and the file name and sha256 are checked against the lock.
Each wheel's METADATA is read: its only run-time requirement must be numpy, and
its numpy specifier must accept every numpy that the Blender versions of its
target ship (see ``TARGETS``).
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path

from wheel_checks import WheelError, check_wheel, sha256_of, wheel_metadata

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "tools" / "wheels.lock"
WHEELS = ROOT / "wheels"
MANIFEST = ROOT / "blender_manifest.toml"


@dataclass(frozen=True)
class Target:
    """One Python ABI that a range of Blender versions uses."""

    name: str  # also the suffix of the built zip, e.g. "blender4.2-5.0"
    blender_min: str  # inclusive
    blender_max: str  # exclusive ("" = open)
    python: str  # pip --python-version
    abi: str  # pip --abi
    numpy: tuple[str, ...]  # numpy versions that these Blender builds ship
    pins: tuple[tuple[str, str], ...]  # (distribution, exact version)


# numpy that Blender ships, from Blender's build_files/build_environment/cmake/versions.cmake:
# 4.2 LTS: 1.24.3 (Python 3.11.9); 4.5 LTS and 5.0: 1.26.4 (Python 3.11); 5.1: 2.3.4 (Python 3.13).
# scipy 1.16 needs numpy >= 1.25.2 and 1.17 needs >= 1.26.4, so Python 3.11 stays on scipy 1.15.
# pytetwild 0.3 imports pyvista at import time: stay on 0.2.x.
TARGETS = (
    Target(
        name="blender4.2-5.0",
        blender_min="4.2.0",
        blender_max="5.1.0",
        python="3.11",
        abi="cp311",
        numpy=("1.24.3", "1.26.4"),
        pins=(("scipy", "1.15.3"), ("pytetwild", "0.2.3"), ("threadpoolctl", "3.8.0"),
              ("cvxopt", "1.3.3")),
    ),
    Target(
        name="blender5.1-up",
        blender_min="5.1.0",
        blender_max="",
        python="3.13",
        abi="cp313",
        numpy=("2.3.4",),
        pins=(("scipy", "1.17.1"), ("pytetwild", "0.2.3"), ("threadpoolctl", "3.8.0"),
              ("cvxopt", "1.3.3")),
    ),
)

# Blender platform -> pip --platform tags to try, oldest system requirement first.
PLATFORMS = {
    "linux-x64": ("manylinux2014_x86_64", "manylinux_2_28_x86_64"),
    "windows-x64": ("win_amd64",),
    # pytetwild only publishes macOS 15 arm64 wheels.
    "macos-arm64": ("macosx_15_0_arm64",),
}


# ---------------------------------------------------------------------------
# Lock file


def read_lock(path: Path = LOCK) -> dict:
    """Return ``{"target": [...], "wheel": [...]}`` from the TOML lock."""
    with open(path, "rb") as fh:
        data = tomllib.load(fh)
    for key in ("target", "wheel"):
        if key not in data:
            raise WheelError(f"{path}: missing [[{key}]] tables")
    return data


def _toml_str(value: str) -> str:
    return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'


def write_lock(targets: list[dict], wheels: list[dict], path: Path = LOCK) -> None:
    lines = [
        "# Wheels bundled in the Strain Morph extension: exact files from PyPI.",
        "# Written by `python tools/fetch_wheels.py --update-lock`; `make wheels` downloads",
        "# exactly these files and checks their sha256. Do not edit by hand.",
        "",
    ]
    for t in targets:
        lines.append("[[target]]")
        for key in ("name", "blender_min", "blender_max", "python", "abi"):
            lines.append(f"{key} = {_toml_str(t[key])}")
        lines.append("numpy = [" + ", ".join(_toml_str(v) for v in t["numpy"]) + "]")
        lines.append("")
    for w in wheels:
        lines.append("[[wheel]]")
        for key in ("filename", "name", "version", "target", "platform", "pip_platform",
                    "sha256", "requires_numpy", "requires_python"):
            lines.append(f"{key} = {_toml_str(w[key])}")
        lines.append(f"size = {int(w['size'])}")
        lines.append("")
    path.write_text("\n".join(lines), encoding="utf-8")


def select(lock: dict, *, platforms=None, targets=None) -> dict:
    """The lock restricted to some platforms and/or targets (None = all)."""
    known_p = {w["platform"] for w in lock["wheel"]}
    known_t = {t["name"] for t in lock["target"]}
    for given, known, what in ((platforms, known_p, "platform"), (targets, known_t, "target")):
        unknown = sorted(set(given or ()) - known)
        if unknown:
            raise WheelError(f"unknown {what} {unknown}; the lock has {sorted(known)}")
    return {
        "target": [t for t in lock["target"] if not targets or t["name"] in targets],
        "wheel": [w for w in lock["wheel"]
                  if (not platforms or w["platform"] in platforms) and (not targets or w["target"] in targets)],
    }


# ---------------------------------------------------------------------------
# pip


def _pip_download(dest: Path, requirement: str, *, pip_platform: str, python: str, abi: str,
                  require_hashes: bool) -> subprocess.CompletedProcess:
    req_file = dest / "requirements.txt"
    req_file.write_text(requirement + "\n", encoding="utf-8")
    cmd = [
        sys.executable, "-m", "pip", "download",
        "--no-deps", "--only-binary=:all:",
        "--platform", pip_platform,
        "--python-version", python,
        "--implementation", "cp",
        "--abi", abi,
        "--dest", str(dest),
        "--disable-pip-version-check",
        "-r", str(req_file),
    ]
    if require_hashes:
        cmd.insert(4, "--require-hashes")
    return subprocess.run(cmd, capture_output=True, text=True)


def _single_wheel(dest: Path) -> Path:
    found = sorted(dest.glob("*.whl"))
    if len(found) != 1:
        raise WheelError(f"expected one wheel in {dest}, found {[p.name for p in found]}")
    return found[0]


def fetch(lock: dict, wheels_dir: Path = WHEELS, *, verbose: bool = True) -> list[Path]:
    """Make ``wheels_dir`` hold every locked wheel with the locked hash; return their paths."""
    targets = {t["name"]: t for t in lock["target"]}
    wheels_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for entry in lock["wheel"]:
        target = targets[entry["target"]]
        path = wheels_dir / entry["filename"]
        if path.exists() and sha256_of(path) == entry["sha256"]:
            check_wheel(path, entry, target)
            paths.append(path)
            continue
        if verbose:
            print(f"downloading {entry['filename']}", flush=True)
        with tempfile.TemporaryDirectory(prefix="strain-morph-wheel-") as tmp:
            tmp_dir = Path(tmp)
            requirement = f"{entry['name']}=={entry['version']} --hash=sha256:{entry['sha256']}"
            proc = _pip_download(tmp_dir, requirement, pip_platform=entry["pip_platform"],
                                 python=target["python"], abi=target["abi"], require_hashes=True)
            if proc.returncode != 0:
                raise WheelError(f"pip download failed for {entry['filename']}:\n{proc.stdout}\n{proc.stderr}")
            got = _single_wheel(tmp_dir)
            check_wheel(got, entry, target)
            shutil.move(str(got), path)
        paths.append(path)
    return paths


def note_unlocked(lock: dict, wheels_dir: Path = WHEELS) -> None:
    """Say which files in ``wheels_dir`` the lock does not name (they are never bundled)."""
    locked = {e["filename"] for e in lock["wheel"]}
    for stale in sorted(wheels_dir.glob("*.whl")):
        if stale.name not in locked:
            print(f"note: {stale.name} is not in the lock and will not be bundled", flush=True)


def verify(lock: dict, wheels_dir: Path = WHEELS) -> list[Path]:
    """Check without network that every locked wheel is present and intact."""
    targets = {t["name"]: t for t in lock["target"]}
    paths = []
    missing = []
    for entry in lock["wheel"]:
        path = wheels_dir / entry["filename"]
        if not path.exists():
            missing.append(entry["filename"])
            continue
        check_wheel(path, entry, targets[entry["target"]])
        paths.append(path)
    if missing:
        raise WheelError("missing wheels (run `make wheels`): " + ", ".join(missing))
    return paths


# ---------------------------------------------------------------------------
# Lock regeneration


def resolve_lock(wheels_dir: Path = WHEELS) -> tuple[list[dict], list[dict]]:
    """Download the pinned versions for every target and platform; return lock tables."""
    targets = []
    wheels = []
    wheels_dir.mkdir(parents=True, exist_ok=True)
    for t in TARGETS:
        targets.append({
            "name": t.name, "blender_min": t.blender_min, "blender_max": t.blender_max,
            "python": t.python, "abi": t.abi, "numpy": list(t.numpy),
        })
        for name, version in t.pins:
            for platform, pip_platforms in PLATFORMS.items():
                errors = []
                for pip_platform in pip_platforms:
                    with tempfile.TemporaryDirectory(prefix="strain-morph-wheel-") as tmp:
                        tmp_dir = Path(tmp)
                        proc = _pip_download(tmp_dir, f"{name}=={version}", pip_platform=pip_platform,
                                             python=t.python, abi=t.abi, require_hashes=False)
                        if proc.returncode != 0:
                            errors.append(f"{pip_platform}: {proc.stderr.strip().splitlines()[-1:]}")
                            continue
                        got = _single_wheel(tmp_dir)
                        meta = wheel_metadata(got)
                        entry = {
                            "filename": got.name, "name": name, "version": version,
                            "target": t.name, "platform": platform, "pip_platform": pip_platform,
                            "sha256": sha256_of(got), "requires_numpy": meta["requires_numpy"],
                            "requires_python": meta["requires_python"], "size": got.stat().st_size,
                        }
                        check_wheel(got, entry, targets[-1])
                        shutil.move(str(got), wheels_dir / got.name)
                        wheels.append(entry)
                        print(f"{t.name:15s} {platform:12s} {got.name}", flush=True)
                        break
                else:
                    raise WheelError(
                        f"no {name}=={version} wheel for Python {t.python} on {platform}:\n  "
                        + "\n  ".join(errors)
                    )
    return targets, wheels


def manifest_wheels_block(wheels: list[dict]) -> str:
    """The manifest's ``wheels = [...]``: each file once (a pure-Python wheel serves every
    platform and Python, so several lock entries name it)."""
    lines = ["wheels = ["]
    lines += [f'  "./wheels/{name}",' for name in dict.fromkeys(w["filename"] for w in wheels)]
    lines.append("]")
    return "\n".join(lines)


WHEELS_BLOCK_RE = re.compile(r"^wheels = \[.*?^\]", re.S | re.M)


def replace_manifest_wheels(manifest_text: str, wheels: list[dict]) -> str:
    if not WHEELS_BLOCK_RE.search(manifest_text):
        raise WheelError("blender_manifest.toml has no `wheels = [` ... `]` block to replace")
    return WHEELS_BLOCK_RE.sub(lambda _m: manifest_wheels_block(wheels), manifest_text, count=1)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--update-lock", action="store_true",
                       help="resolve the pins again, rewrite tools/wheels.lock and the manifest's wheels")
    group.add_argument("--verify", action="store_true", help="only check ./wheels/ against the lock")
    parser.add_argument("--wheels-dir", type=Path, default=WHEELS)
    parser.add_argument("--platform", action="append", dest="platforms",
                        help="only the wheels of this Blender platform (repeatable), e.g. linux-x64")
    parser.add_argument("--target", action="append", dest="targets",
                        help="only the wheels of this lock target (repeatable), e.g. blender4.2-5.0")
    args = parser.parse_args(argv)
    try:
        if args.update_lock:
            targets, wheels = resolve_lock(args.wheels_dir)
            write_lock(targets, wheels)
            MANIFEST.write_text(replace_manifest_wheels(MANIFEST.read_text(encoding="utf-8"), wheels),
                                encoding="utf-8")
            print(f"wrote {LOCK.relative_to(ROOT)} ({len(wheels)} wheels) and the wheels of "
                  f"{MANIFEST.relative_to(ROOT)}")
            return 0
        full = read_lock()
        lock = select(full, platforms=args.platforms, targets=args.targets)
        paths = verify(lock, args.wheels_dir) if args.verify else fetch(lock, args.wheels_dir)
        note_unlocked(full, args.wheels_dir)
    except WheelError as ex:
        print(f"error: {ex}", file=sys.stderr)
        return 1
    total = sum(p.stat().st_size for p in paths)
    print(f"{len(paths)} wheels verified in {args.wheels_dir} ({total / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
