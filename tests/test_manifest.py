"""blender_manifest.toml, tools/wheels.lock and the staged manifests are valid and agree.

Uses Blender's own validator (``blender_ext.py`` from the bpy wheel). No network: the
wheels themselves are only checked when ``wheels/`` has been filled (``make wheels``).
"""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

import build_extension  # noqa: E402
import fetch_wheels  # noqa: E402
import wheel_checks  # noqa: E402

pytestmark = pytest.mark.blender

MANIFEST_TEXT = build_extension.MANIFEST.read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def blender_ext():
    pytest.importorskip("bpy")
    return build_extension.load_blender_ext()


@pytest.fixture(scope="module")
def manifest():
    return tomllib.loads(MANIFEST_TEXT)


@pytest.fixture(scope="module")
def lock():
    return fetch_wheels.read_lock()


def _validate_text(blender_ext, text, tmp_path):
    """Blender's manifest validation (strict, as ``blender_ext.py build`` does): list of errors.

    The validator returns either its list of errors or the parsed manifest; anything else fails.
    """
    path = tmp_path / "blender_manifest.toml"
    path.write_text(text, encoding="utf-8")
    result = blender_ext.pkg_manifest_from_toml_and_validate_all_errors(str(path), strict=True)
    if isinstance(result, list):
        return result
    assert isinstance(result, blender_ext.PkgManifest), result
    return []


# ---------------------------------------------------------------------------
# Blender's validator


def test_root_manifest_passes_blenders_validator(blender_ext, tmp_path):
    assert _validate_text(blender_ext, MANIFEST_TEXT, tmp_path) == []


def test_permission_reasons_are_short(manifest):
    assert manifest["permissions"], "the add-on writes a cache, so it declares `files`"
    for name, reason in manifest["permissions"].items():
        assert 0 < len(reason) <= 64 and reason[-1].isalnum(), (name, reason)


@pytest.mark.parametrize("target_index", [0, 1])
def test_staged_manifest_of_each_target_validates(blender_ext, lock, tmp_path, target_index):
    """What goes into each zip: Blender's `validate` on a staged directory (no wheels needed)."""
    target = lock["target"][target_index]
    wheels = [w for w in lock["wheel"] if w["target"] == target["name"]]
    text = build_extension.target_manifest_text(MANIFEST_TEXT, target, wheels, ["linux-x64", "windows-x64",
                                                                                "macos-arm64"])
    (tmp_path / "blender_manifest.toml").write_text(text, encoding="utf-8")
    (tmp_path / "__init__.py").write_text("def register():\n    pass\n\ndef unregister():\n    pass\n")
    proc = subprocess.run([sys.executable, str(build_extension.find_blender_ext()), "validate", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    staged = tomllib.loads(text)
    assert staged["blender_version_min"] == target["blender_min"]
    assert staged.get("blender_version_max", "") == target["blender_max"]
    # every locked file once (the pure-Python wheel is locked once per platform)
    assert staged["wheels"] == ["./wheels/" + f for f in dict.fromkeys(w["filename"] for w in wheels)]


# ---------------------------------------------------------------------------
# Agreement between manifest, lock, package and pyproject


def test_sources_agree():
    assert build_extension.consistency_errors() == []


def test_versions_agree(manifest):
    assert manifest["version"] == build_extension.package_version() == build_extension.pyproject_version()


@pytest.mark.parametrize("change, expected", [
    (lambda m, l: m.update(version="0.2.0"), "versions disagree"),
    (lambda m, l: m.update(tagline="x" * 65), "tagline"),
    (lambda m, l: m.update(tagline="Morphs meshes."), "punctuation"),
    (lambda m, l: m.update(platforms=["linux-x64", "amiga-m68k"]), "platforms"),
    (lambda m, l: m.update(license=["GPL-3.0-or-later"]), "SPDX"),
    (lambda m, l: m.update(blender_version_min="4.1.0"), "4.2.0 or later"),
    (lambda m, l: m["wheels"].pop(), "manifest wheels differ"),
    (lambda m, l: m["wheels"].append("./wheels/numpy-1.26.4-cp311-cp311-win_amd64.whl"), "manifest wheels differ"),
    (lambda m, l: m["wheels"].append(m["wheels"][0]), "twice"),
    (lambda m, l: l["wheel"].append(dict(l["wheel"][0])), "need exactly 1"),
    (lambda m, l: l["wheel"][0].update(platform="linux-arm64"), "not declared"),
])
def test_consistency_check_catches(manifest, lock, change, expected):
    import copy

    m, l = copy.deepcopy(manifest), copy.deepcopy(lock)
    change(m, l)
    errors = build_extension.consistency_errors(m, l)
    assert any(expected in e for e in errors), errors


# ---------------------------------------------------------------------------
# The lock: platforms, Python versions, numpy


def test_each_target_has_one_wheel_per_package_per_platform(manifest, lock):
    """Blender 4.2.0 keeps the highest version of each package among the platform's wheels,
    without looking at the Python tag, so each zip must hold exactly one per package."""
    for target in lock["target"]:
        for platform in manifest["platforms"]:
            names = [w["name"] for w in lock["wheel"] if w["target"] == target["name"] and w["platform"] == platform]
            assert sorted(names) == ["cvxopt", "pytetwild", "scipy", "threadpoolctl"], (target["name"], platform, names)


def test_wheel_platform_tags_match_their_platform_only(blender_ext, manifest, lock):
    for w in lock["wheel"]:
        ok = {p for p in manifest["platforms"]
              if blender_ext.blender_platform_compatible_with_wheel_platform_from_filepath(p, w["filename"])}
        pure = w["filename"].endswith("-none-any.whl")  # serves every platform
        assert ok == (set(manifest["platforms"]) if pure else {w["platform"]}), (w["filename"], ok)


def _python_compatible(blender_ext, filename, python):
    """Blender 5.0's rule: the Python tag names this version, or a stable-ABI tag an older one."""
    python_tag, abi_tag, _platform = Path(filename).stem.split("-")[-3:]
    current = tuple(int(x) for x in python.split("."))
    versions = blender_ext.python_versions_from_wheel_python_tag(python_tag)
    assert not isinstance(versions, str), versions
    abi3 = blender_ext.python_versions_from_wheel_abi_tag(abi_tag, stable_only=True)
    for v in versions:
        if v == current or (len(v) == 1 and v[0] == current[0]):
            return True
        if not isinstance(abi3, str) and (current[0],) in abi3 and current >= v:
            return True
    return False


def test_wheel_python_tags_match_their_target_only(blender_ext, lock):
    for w in lock["wheel"]:
        ok = {t["name"] for t in lock["target"] if _python_compatible(blender_ext, w["filename"], t["python"])}
        pure = w["filename"].endswith("-none-any.whl")  # one Python 3 wheel serves every target
        assert ok == ({t["name"] for t in lock["target"]} if pure else {w["target"]}), (w["filename"], ok)


def test_targets_cover_blender_42_onwards_without_gaps(lock):
    targets = sorted(lock["target"], key=lambda t: tuple(int(x) for x in t["blender_min"].split(".")))
    assert targets[0]["blender_min"] == "4.2.0"
    for a, b in zip(targets, targets[1:]):
        assert a["blender_max"] == b["blender_min"]
    assert targets[-1]["blender_max"] == ""
    assert {t["python"] for t in targets} == {"3.11", "3.13"}


def test_numpy_is_never_bundled(lock):
    assert not [w for w in lock["wheel"] if w["name"].lower() == "numpy"]


def test_pytetwild_stays_below_0_3(lock):
    Version = wheel_checks.Version

    for w in lock["wheel"]:
        if w["name"] == "pytetwild":
            assert Version("0.2.3") <= Version(w["version"]) < Version("0.3")


def test_each_wheel_accepts_the_numpy_its_blender_ships(lock):
    """Blender 4.2 ships numpy 1.24.3, 4.5/5.0 ship 1.26.4 (Python 3.11), 5.1 ships 2.3.4 (3.13)."""
    Version = wheel_checks.Version

    targets = {t["name"]: t for t in lock["target"]}
    # The lock must carry Blender's numpy for each Python, not an empty list.
    assert any(Version(v) < Version("1.25") for v in targets["blender4.2-5.0"]["numpy"])
    assert any(Version(v).major == 2 for v in targets["blender5.1-up"]["numpy"])
    for w in lock["wheel"]:
        wheel_checks.check_numpy_accepts(w["requires_numpy"], targets[w["target"]]["numpy"], w["filename"])


def test_numpy_check_rejects_a_scipy_that_needs_newer_numpy():
    # scipy 1.17's own requirement against Blender 4.2's numpy.
    with pytest.raises(wheel_checks.WheelError, match="1.24.3"):
        wheel_checks.check_numpy_accepts("<2.7,>=1.26.4", ["1.24.3", "1.26.4"], "scipy-1.17.1-cp311")


def test_lock_matches_the_pins_in_fetch_wheels(lock):
    assert [t["name"] for t in lock["target"]] == [t.name for t in fetch_wheels.TARGETS]
    for t in fetch_wheels.TARGETS:
        locked = {(w["name"], w["version"]) for w in lock["wheel"] if w["target"] == t.name}
        assert locked == set(t.pins), t.name


def test_downloaded_wheels_match_the_lock(lock):
    """sha256, file names and METADATA (numpy requirement, no other run-time needs)."""
    present = [w for w in lock["wheel"] if (fetch_wheels.WHEELS / w["filename"]).exists()]
    if not present:
        pytest.skip("wheels/ is empty: run `make wheels`")
    fetch_wheels.verify({"target": lock["target"], "wheel": present})


# ---------------------------------------------------------------------------
# What gets staged


def test_staging_skips_tests_caches_and_dev_files(tmp_path):
    pkg = tmp_path / "pkg"
    for rel in ["__init__.py", "core/a.py", "core/__pycache__/a.cpython-311.pyc", "core/b.pyc",
                "tests/test_a.py", "core/test_b.py", ".hidden", "core/.DS_Store", "conftest.py",
                "blender/icons/arrow.png"]:
        (pkg / rel).parent.mkdir(parents=True, exist_ok=True)
        (pkg / rel).write_text("x")
    got = sorted(p.relative_to(pkg).as_posix() for p in build_extension._package_files(pkg))
    assert got == ["__init__.py", "blender/icons/arrow.png", "core/a.py"]


def test_lock_selection_by_platform_and_target(lock):
    sel = fetch_wheels.select(lock, platforms=["linux-x64"], targets=["blender4.2-5.0"])
    assert [t["name"] for t in sel["target"]] == ["blender4.2-5.0"]
    assert sorted(w["name"] for w in sel["wheel"]) == ["cvxopt", "pytetwild", "scipy", "threadpoolctl"]
    with pytest.raises(fetch_wheels.WheelError, match="unknown platform"):
        fetch_wheels.select(lock, platforms=["linux-arm64"])
