#!/usr/bin/env python3
"""Stage, validate and build the Strain Morph extension zips with Blender's own tool.

Usage::

    python tools/build_extension.py [build] [--platform linux-x64] [--target blender4.2-5.0]
    python tools/build_extension.py validate

``build`` (the default, run by ``make extension``) checks that the repository-root
``blender_manifest.toml`` (the source of truth), ``tools/wheels.lock``,
``strain_morph.__version__`` and ``pyproject.toml`` agree, then for each target
Python of the lock (cp311 for Blender 4.2-5.0, cp313 for Blender 5.1+):

1. stages ``build/extension/<target>/``: the contents of ``strain_morph/`` (so the
   zip's root is the package; no tests, caches or ``.pyc``), the manifest (with
   that target's wheels and Blender version range) and ``wheels/``;
2. runs ``blender_ext.py validate`` on the staged directory;
3. runs ``blender_ext.py build --split-platforms`` into ``dist/``, giving
   ``dist/strain_morph-<version>-<target>-<platform>.zip``;

and prints the files in ``dist/`` and their sizes. ``validate`` does steps 1-2 only.

Why one zip per Python as well as per platform: Blender 4.2.0 does not filter an
extension's wheels by Python version (it only checks the platform, then keeps the
highest version of each package), so a zip holding both cp311 and cp313 wheels would
install the cp313 scipy into Blender 4.2's Python 3.11. Blender 4.2.23+ and 4.3+
filter by Python version, but the LTS line must work from 4.2.0.

``blender_ext.py`` ships inside the bpy wheel
(``bpy/<major.minor>/scripts/addons_core/bl_pkg/cli/blender_ext.py``); it is run with
the Python that runs this script (``make extension`` uses the project venv).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

import fetch_wheels  # noqa: E402  (tools/fetch_wheels.py)

PACKAGE = ROOT / "strain_morph"
MANIFEST = ROOT / "blender_manifest.toml"
PYPROJECT = ROOT / "pyproject.toml"
STAGE = ROOT / "build" / "extension"
DIST = ROOT / "dist"

# Never copied from strain_morph/ into the zip.
EXCLUDE_DIRS = {"__pycache__", "tests", "test", ".pytest_cache", ".mypy_cache", ".ruff_cache"}
EXCLUDE_SUFFIXES = (".pyc", ".pyo", ".orig", ".rej", ".swp", "~")
EXCLUDE_NAMES = {".DS_Store", "Makefile", "pyproject.toml", "setup.py", "setup.cfg", "conftest.py"}


# The platform names Blender's extension system uses.
BLENDER_PLATFORMS = {"windows-x64", "windows-arm64", "macos-x64", "macos-arm64", "linux-x64"}


class BuildError(RuntimeError):
    pass


# ---------------------------------------------------------------------------
# Blender's tool


def find_blender_ext() -> Path:
    """Locate ``blender_ext.py`` in the bpy module importable by this Python."""
    import importlib.util

    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise BuildError("the bpy module is not installed in this Python; run `make venv`")
    bpy_dir = Path(list(spec.submodule_search_locations)[0])
    found = sorted(bpy_dir.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        raise BuildError(f"blender_ext.py not found under {bpy_dir}")
    return found[-1]


def load_blender_ext():
    """Import Blender's ``blender_ext.py`` as a module (for its validators)."""
    import importlib.util

    path = find_blender_ext()
    name = "blender_ext"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def run_blender_ext(*args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(find_blender_ext()), *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        raise BuildError(f"{' '.join(cmd[1:])} failed:\n{proc.stdout}{proc.stderr}")
    return proc


# ---------------------------------------------------------------------------
# Consistency of the sources


def package_version() -> str:
    text = (PACKAGE / "__init__.py").read_text(encoding="utf-8")
    m = re.search(r'^__version__\s*=\s*["\']([^"\']+)["\']', text, re.M)
    if not m:
        raise BuildError("strain_morph/__init__.py has no __version__")
    return m.group(1)


def pyproject_version() -> str:
    with open(PYPROJECT, "rb") as fh:
        return tomllib.load(fh)["project"]["version"]


def read_manifest(path: Path = MANIFEST) -> dict:
    with open(path, "rb") as fh:
        return tomllib.load(fh)


def consistency_errors(manifest: dict | None = None, lock: dict | None = None) -> list[str]:
    """Everything that must agree between manifest, lock, package and pyproject."""
    manifest = read_manifest() if manifest is None else manifest
    lock = fetch_wheels.read_lock() if lock is None else lock
    errors = []

    versions = {
        "blender_manifest.toml": manifest.get("version"),
        "strain_morph.__version__": package_version(),
        "pyproject.toml": pyproject_version(),
    }
    if len(set(versions.values())) != 1:
        errors.append("versions disagree: " + ", ".join(f"{k} = {v}" for k, v in versions.items()))

    tagline = manifest.get("tagline", "")
    if not tagline or len(tagline) > 64:
        errors.append(f"tagline must have 1 to 64 characters, has {len(tagline)}")
    elif not tagline[-1].isalnum():
        errors.append(f"tagline must not end with punctuation: {tagline!r}")

    # Blender's validator does not check these.
    platforms = manifest.get("platforms", [])
    unknown = sorted(set(platforms) - BLENDER_PLATFORMS)
    if unknown or not platforms:
        errors.append(f"platforms must be a non-empty subset of {sorted(BLENDER_PLATFORMS)}, found {platforms}")
    if not all(isinstance(x, str) and x.startswith("SPDX:") for x in manifest.get("license", [])):
        errors.append(f"license entries must be SPDX:<identifier>, found {manifest.get('license')}")
    vmin = manifest.get("blender_version_min", "0.0.0")
    if not re.fullmatch(r"\d+\.\d+\.\d+", vmin) or tuple(map(int, vmin.split("."))) < (4, 2, 0):
        errors.append(f"blender_version_min must be 4.2.0 or later (extensions), found {vmin}")

    listed = manifest.get("wheels", [])
    if len(listed) != len(set(listed)):
        errors.append("blender_manifest.toml lists a wheel twice")
    locked = ["./wheels/" + w["filename"] for w in lock["wheel"]]
    if set(listed) != set(locked):
        missing = sorted(set(locked) - set(listed))
        extra = sorted(set(listed) - set(locked))
        errors.append(f"manifest wheels differ from tools/wheels.lock: missing {missing}, not locked {extra}")

    target_names = [t["name"] for t in lock["target"]]
    for target in lock["target"]:
        names = {w["name"] for w in lock["wheel"] if w["target"] == target["name"]}
        for platform in platforms:
            for name in sorted(names):
                n = sum(1 for w in lock["wheel"]
                        if w["target"] == target["name"] and w["platform"] == platform and w["name"] == name)
                if n != 1:
                    errors.append(f"{target['name']} {platform}: {n} {name} wheels locked, need exactly 1")
    for w in lock["wheel"]:
        if w["target"] not in target_names:
            errors.append(f"{w['filename']}: unknown target {w['target']!r}")
        if w["platform"] not in platforms:
            errors.append(f"{w['filename']}: platform {w['platform']} not declared in the manifest")
    return errors


# ---------------------------------------------------------------------------
# Staging


def _package_files(package: Path = PACKAGE) -> list[Path]:
    """The run-time files of the package: no tests, caches, byte code or dot-files."""
    files = []
    for dirpath, dirnames, filenames in os.walk(package):
        dirnames[:] = sorted(d for d in dirnames if d not in EXCLUDE_DIRS and not d.startswith("."))
        for name in sorted(filenames):
            if name.startswith(".") or name in EXCLUDE_NAMES or name.endswith(EXCLUDE_SUFFIXES):
                continue
            if name.startswith("test_") and name.endswith(".py"):
                continue
            files.append(Path(dirpath) / name)
    return files


def target_manifest_text(manifest_text: str, target: dict, wheels: list[dict], platforms: list[str]) -> str:
    """The root manifest specialised to one target: its wheels, platforms and Blender range."""
    text = fetch_wheels.replace_manifest_wheels(manifest_text, wheels)
    text, n = re.subn(r'^platforms = \[.*?\]', "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]",
                      text, count=1, flags=re.M | re.S)
    if n != 1:
        raise BuildError("blender_manifest.toml has no `platforms = [...]` line")
    bounds = f'blender_version_min = "{target["blender_min"]}"'
    if target["blender_max"]:
        bounds += f'\nblender_version_max = "{target["blender_max"]}"'
    text, n = re.subn(r'^blender_version_min = "[^"]*"', bounds, text, count=1, flags=re.M)
    if n != 1:
        raise BuildError("blender_manifest.toml has no `blender_version_min` line")
    return text


def stage(target: dict, lock: dict, platforms: list[str], stage_root: Path = STAGE) -> Path:
    """Fill ``build/extension/<target>/`` with what the zip holds; return the directory."""
    out = stage_root / target["name"]
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    for src in _package_files():
        dst = out / src.relative_to(PACKAGE)
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dst)
    wheels = [w for w in lock["wheel"] if w["target"] == target["name"] and w["platform"] in platforms]
    (out / "wheels").mkdir()
    once = {w["filename"]: w for w in wheels}.values()  # a pure-Python wheel serves every platform
    for w in once:
        src = fetch_wheels.WHEELS / w["filename"]
        dst = out / "wheels" / w["filename"]
        try:
            os.link(src, dst)
        except OSError:
            shutil.copy2(src, dst)
    text = target_manifest_text(MANIFEST.read_text(encoding="utf-8"), target, wheels, platforms)
    (out / "blender_manifest.toml").write_text(text, encoding="utf-8")
    return out


def prepare(platforms: list[str] | None, targets: list[str] | None) -> list[tuple[dict, Path]]:
    manifest = read_manifest()
    lock = fetch_wheels.read_lock()
    errors = consistency_errors(manifest, lock)
    if errors:
        raise BuildError("inconsistent sources:\n  " + "\n  ".join(errors))
    declared = manifest["platforms"]
    platforms = declared if not platforms else platforms
    unknown = sorted(set(platforms) - set(declared))
    if unknown:
        raise BuildError(f"platforms {unknown} are not declared in blender_manifest.toml ({declared})")
    chosen = [t for t in lock["target"] if not targets or t["name"] in targets]
    if targets and len(chosen) != len(set(targets)):
        raise BuildError(f"unknown target in {targets}; the lock has {[t['name'] for t in lock['target']]}")
    wanted = {"target": chosen, "wheel": [w for w in lock["wheel"]
                                         if w["platform"] in platforms and w["target"] in {t["name"] for t in chosen}]}
    fetch_wheels.verify(wanted)
    staged = []
    for target in chosen:
        out = stage(target, lock, platforms)
        proc = run_blender_ext("validate", str(out))
        print(f"validated {out.relative_to(ROOT)}: {proc.stdout.strip()}", flush=True)
        staged.append((target, out))
    return staged


def build(platforms: list[str] | None = None, targets: list[str] | None = None,
          output_dir: Path = DIST) -> list[Path]:
    staged = prepare(platforms, targets)
    output_dir.mkdir(parents=True, exist_ok=True)
    version = read_manifest()["version"]
    built = []
    for target, out in staged:
        base = output_dir / f"strain_morph-{version}-{target['name']}.zip"
        for old in output_dir.glob(f"strain_morph-{version}-{target['name']}-*.zip"):
            old.unlink()
        run_blender_ext("build", "--source-dir", str(out), "--output-filepath", str(base), "--split-platforms")
        new = sorted(output_dir.glob(f"strain_morph-{version}-{target['name']}-*.zip"))
        if not new:
            raise BuildError(f"blender_ext.py build produced no zip for {target['name']}")
        built += new
    return built


def print_dist(output_dir: Path = DIST) -> None:
    files = sorted(output_dir.glob("*.zip"))
    width = max((len(f.name) for f in files), default=0)
    print(f"{output_dir.relative_to(ROOT) if output_dir.is_relative_to(ROOT) else output_dir}/:")
    for f in files:
        print(f"  {f.name:{width}s}  {f.stat().st_size / 1e6:7.1f} MB")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", nargs="?", default="build", choices=("build", "validate"))
    parser.add_argument("--platform", action="append", dest="platforms",
                        help="build only this Blender platform (repeatable), e.g. linux-x64")
    parser.add_argument("--target", action="append", dest="targets",
                        help="build only this target of tools/wheels.lock (repeatable), e.g. blender4.2-5.0")
    parser.add_argument("--output-dir", type=Path, default=DIST)
    args = parser.parse_args(argv)
    try:
        if args.command == "validate":
            prepare(args.platforms, args.targets)
            return 0
        build(args.platforms, args.targets, args.output_dir)
    except (BuildError, fetch_wheels.WheelError) as ex:
        print(f"error: {ex}", file=sys.stderr)
        return 1
    print_dist(args.output_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
