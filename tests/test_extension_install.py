"""End to end: the built linux-x64 zip installs, runs and uninstalls in a clean Blender.

A separate virtual environment holds only ``bpy`` (and the numpy it needs), no scipy
and no pytetwild, so the add-on can only work through the wheels bundled in the zip.
It is created once under ``build/.venv-ext-<bpy>`` and reused while its stamp matches.
Blender runs in a child process with BLENDER_USER_RESOURCES / _CONFIG / _EXTENSIONS
and HOME pointing into a temporary directory, so nothing touches the real home.

By default it runs against Blender 5.0.1 (the newest on Python 3.11) and 4.2.0 (the
oldest the manifest accepts, whose wheel handling differs: see tools/build_extension.py).
``STRAIN_MORPH_EXT_BPY="4.5.0 4.2.23"`` (for example) chooses other bpy versions; numpy
is pinned to the version each Blender release ships.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

import build_extension  # noqa: E402
import fetch_wheels  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.blender]

BPY_VERSIONS = os.environ.get("STRAIN_MORPH_EXT_BPY", "5.0.1 4.2.0").split()
# numpy that the real Blender of that minor version ships (the bpy wheel of 4.2 does not pin it).
BLENDER_NUMPY = {"4.2": "1.24.3", "4.3": "1.24.3", "4.4": "1.26.4", "4.5": "1.26.4", "5.0": "1.26.4"}
PLATFORM = "linux-x64"
# The exit status is checked too: the bpy module of Blender 4.2 segfaults at exit once a
# PropertyGroup with a Python get= callback was ever registered (5.0.1 does not), which
# the add-on must keep avoiding.


# ---------------------------------------------------------------------------
# Fixtures: a bpy-only venv, the zip


def _venv_python(venv: Path) -> Path:
    return venv / "bin" / "python"


@pytest.fixture(scope="module", params=BPY_VERSIONS, ids=lambda v: f"bpy{v}")
def ext_venv(request) -> Path:
    """A venv with bpy only; cached under build/ and keyed on a stamp."""
    bpy_version = request.param
    minor = ".".join(bpy_version.split(".")[:2])
    requirements = [f"bpy=={bpy_version}"]
    if minor in BLENDER_NUMPY:
        requirements.append(f"numpy=={BLENDER_NUMPY[minor]}")
    venv = ROOT / "build" / f".venv-ext-{bpy_version}"
    stamp = venv / ".stamp"
    want = json.dumps({"requirements": requirements, "python": sys.version.split()[0]})
    if not (stamp.exists() and stamp.read_text() == want and _venv_python(venv).exists()):
        if venv.exists():
            shutil.rmtree(venv)
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        proc = subprocess.run(
            [str(_venv_python(venv)), "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
             *requirements],
            capture_output=True, text=True)
        assert proc.returncode == 0, f"pip install {requirements} failed:\n{proc.stdout}\n{proc.stderr}"
        stamp.write_text(want)
    probe = subprocess.run(
        [str(_venv_python(venv)), "-c",
         "import importlib.util as u; print([n for n in ('scipy', 'pytetwild', 'threadpoolctl', 'cvxopt', 'strain_morph') "
         "if u.find_spec(n) is not None])"],
        capture_output=True, text=True, check=True, cwd=venv)
    assert probe.stdout.strip() == "[]", f"the test venv must not have these: {probe.stdout}"
    return venv


def _python_of(venv: Path) -> str:
    out = subprocess.run([str(_venv_python(venv)), "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
                         capture_output=True, text=True, check=True)
    return out.stdout.strip()


@pytest.fixture(scope="module")
def lock() -> dict:
    return fetch_wheels.read_lock()


@pytest.fixture(scope="module")
def target(lock) -> dict:
    """The lock target (Blender range) for the Python of this machine's bpy."""
    python = "%d.%d" % sys.version_info[:2]
    found = [t for t in lock["target"] if t["python"] == python]
    assert len(found) == 1, f"no single lock target for Python {python}"
    return found[0]


@pytest.fixture(scope="module")
def linux_zip(target, tmp_path_factory) -> Path:
    """Download the locked wheels (if needed) and build the linux-x64 zip for ``target``."""
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "fetch_wheels.py"),
                           "--platform", PLATFORM, "--target", target["name"]],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = tmp_path_factory.mktemp("dist")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "build_extension.py"), "build",
         "--platform", PLATFORM, "--target", target["name"], "--output-dir", str(out)],
        capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    zips = sorted(out.glob("*.zip"))
    assert [z.name for z in zips] == [f"strain_morph-{build_extension.package_version()}-"
                                      f"{target['name']}-{PLATFORM.replace('-', '_')}.zip"]
    return zips[0]


# ---------------------------------------------------------------------------
# The zip's contents

DEV_PATTERNS = [
    r"(^|/)__pycache__(/|$)", r"\.py[co]$", r"(^|/)\.", r"(^|/)tests?/", r"(^|/)test_[^/]*\.py$",
    r"(^|/)conftest\.py$", r"^bench/", r"^tools/", r"^docs/", r"^assets/", r"^build/", r"^dist/",
    r"^Makefile$", r"^pyproject\.toml$", r"^README", r"^setup\.(py|cfg)$", r"\.egg-info(/|$)",
    r"^strain_morph/",
]


def test_zip_holds_only_runtime_files(linux_zip, lock, target):
    with zipfile.ZipFile(linux_zip) as zf:
        names = zf.namelist()
        manifest = tomllib.loads(zf.read("blender_manifest.toml").decode("utf-8"))
    dev = [n for n in names if any(re.search(p, n) for p in DEV_PATTERNS)]
    assert dev == [], f"development files in the zip: {dev}"
    # The root is the package: Blender imports __init__.py from there.
    assert "__init__.py" in names
    assert "core/__init__.py" in names and "blender/__init__.py" in names
    # Every run-time file of the package is there, and nothing else but manifest + wheels.
    package = {p.relative_to(ROOT / "strain_morph").as_posix() for p in build_extension._package_files()}
    wheels = {n for n in names if n.startswith("wheels/")}
    assert set(names) - wheels - {"blender_manifest.toml"} == package
    locked = {"wheels/" + w["filename"] for w in lock["wheel"]
              if w["target"] == target["name"] and w["platform"] == PLATFORM}
    assert wheels == locked
    assert {"wheels/" + Path(w).name for w in manifest["build"]["generated"]["wheels"]} == locked
    assert manifest["build"]["generated"]["platforms"] == [PLATFORM]
    assert manifest["blender_version_min"] == target["blender_min"]
    assert manifest.get("blender_version_max", "") == target["blender_max"]


def test_zip_wheels_are_the_locked_files(linux_zip, lock):
    by_name = {w["filename"]: w for w in lock["wheel"]}
    with zipfile.ZipFile(linux_zip) as zf:
        for info in zf.infolist():
            if info.filename.startswith("wheels/"):
                data = zf.read(info)
                assert hashlib.sha256(data).hexdigest() == by_name[Path(info.filename).name]["sha256"]


# ---------------------------------------------------------------------------
# Install, enable, bake, disable, uninstall in a clean Blender

BLENDER_SCRIPT = textwrap.dedent(r'''
    import json, os, re, sys, traceback
    import importlib.util
    import bpy, addon_utils

    report = {"blender": bpy.app.version_string}
    def strain_names():
        return sorted(n for n in dir(bpy.types) if re.match(r"strain_?morph", n, re.I))

    report["before"] = {
        "scipy": importlib.util.find_spec("scipy") is not None,
        "pytetwild": importlib.util.find_spec("pytetwild") is not None,
        "threadpoolctl": importlib.util.find_spec("threadpoolctl") is not None,
        "cvxopt": importlib.util.find_spec("cvxopt") is not None,
        "types": strain_names(),
    }
    prefs = bpy.context.preferences
    repo_dir = os.environ["SM_REPO_DIR"]
    bpy.ops.preferences.extension_repo_add(
        name="strain_morph_test", type='LOCAL', use_custom_directory=True, custom_directory=repo_dir)
    repo = [r for r in prefs.extensions.repos if r.name == "strain_morph_test"][0]
    report["repo_module"] = repo.module
    modname = "bl_ext.%s.strain_morph" % repo.module
    report["install"] = sorted(bpy.ops.extensions.package_install_files(
        filepath=os.environ["SM_ZIP"], repo=repo.module, enable_on_install=True))
    report["enabled"] = modname in prefs.addons
    report["in_sys_modules"] = modname in sys.modules
    report["extensions_dir"] = bpy.utils.user_resource('EXTENSIONS')
    report["package_dir"] = os.path.join(repo_dir, "strain_morph")

    import numpy, scipy, scipy.sparse.linalg, pytetwild, threadpoolctl, cvxopt
    report["files"] = {"numpy": numpy.__file__, "scipy": scipy.__file__, "pytetwild": pytetwild.__file__,
                       "threadpoolctl": threadpoolctl.__file__, "cvxopt": cvxopt.__file__}
    import importlib
    chol = importlib.import_module(modname + ".core.cholesky")
    report["cholesky"] = chol.AVAILABLE
    # a factor made in a child process (as beside the interface): its interpreter finds the
    # bundled cvxopt too
    K = scipy.sparse.diags([-numpy.ones(49), 2.5 * numpy.ones(50), -numpy.ones(49)], [-1, 0, 1]).tocsc()
    b = numpy.arange(50.0)
    x = chol.SparseCholesky(K, child=True).factor(K).solve(b)
    report["cholesky_child"] = float(numpy.abs(K @ x - b).max())
    report["versions"] = {"numpy": numpy.__version__, "scipy": scipy.__version__}
    report["registered"] = {"types": strain_names(), "ops": sorted(dir(bpy.ops.strain_morph))}
    report["object_props"] = hasattr(bpy.types.Object, "strain_morph")

    # A small bake through the operator: an icosphere into a stretched, bent copy.
    bake = {}
    if hasattr(bpy.ops.strain_morph, "bake"):
        bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=2, radius=1.0)
        src = bpy.context.active_object
        src.name = "SM_Source"
        n = len(src.data.vertices)
        co = numpy.empty(3 * n)
        src.data.vertices.foreach_get("co", co)
        co = co.reshape(n, 3)
        x, y, z = co.T
        angle = 0.4 * z
        tgt_co = numpy.column_stack([1.3 * (x * numpy.cos(angle) - y * numpy.sin(angle)),
                                     x * numpy.sin(angle) + y * numpy.cos(angle), 0.8 * z])
        me = src.data.copy()
        me.vertices.foreach_set("co", tgt_co.ravel())
        me.update()
        tgt = bpy.data.objects.new("SM_Target", me)
        bpy.context.scene.collection.objects.link(tgt)
        tgt.location.x = 3.0
        frames = 3
        try:
            bake["result"] = sorted(bpy.ops.strain_morph.bake(
                source=src.name, target=tgt.name, frames=frames, frame_start=1))
        except Exception:
            bake["result"] = ["EXCEPTION"]
            bake["traceback"] = traceback.format_exc()
        keys = src.data.shape_keys.key_blocks if src.data.shape_keys else []
        ours = [k for k in keys if k.name.startswith("Morph ")]  # the default bake name
        bake["frames"] = frames
        bake["keys"] = [k.name for k in ours]
        def key_co(k):
            a = numpy.empty(3 * n)
            k.data.foreach_get("co", a)
            return a.reshape(n, 3)
        if ours:
            size = float(numpy.linalg.norm(co.max(0) - co.min(0)))
            bake["first_vs_source"] = float(numpy.abs(key_co(ours[0]) - co).max()) / size
            bake["last_vs_target"] = float(numpy.abs(key_co(ours[-1]) - tgt_co).max()) / size
            bake["finite"] = bool(all(numpy.isfinite(key_co(k)).all() for k in ours))
    report["bake"] = bake

    # Disable: nothing of ours may stay registered (Blender keeps disabled add-ons'
    # modules in sys.modules; uninstalling an enabled extension purges them).
    bpy.ops.preferences.addon_disable(module=modname)
    report["after_disable"] = {
        "enabled": modname in prefs.addons,
        "types": strain_names(),
        "ops": sorted(dir(bpy.ops.strain_morph)),
        "object_props": hasattr(bpy.types.Object, "strain_morph"),
        "scene_props": hasattr(bpy.types.Scene, "strain_morph"),
    }
    # Enable again (register after unregister must work), then uninstall it as the
    # Preferences button does, while enabled, and look for leftovers.
    bpy.ops.preferences.addon_enable(module=modname)
    report["reenabled"] = {"enabled": modname in prefs.addons, "types": strain_names()}
    report["uninstall"] = sorted(bpy.ops.extensions.package_uninstall(
        repo_directory=repo_dir, pkg_id="strain_morph"))
    report["after"] = {
        "enabled": modname in prefs.addons,
        "modules": sorted(m for m in sys.modules if m == modname or m.startswith(modname + ".")),
        "types": strain_names(),
        "ops": sorted(dir(bpy.ops.strain_morph)),
        "object_props": hasattr(bpy.types.Object, "strain_morph"),
        "scene_props": hasattr(bpy.types.Scene, "strain_morph"),
        "package_dir_exists": os.path.exists(os.path.join(repo_dir, "strain_morph")),
        # Blender removes the wheels of an extension that no longer needs them.
        "wheel_packages_left": sorted(
            name for name in ("scipy", "pytetwild", "cvxopt")
            if os.path.exists(os.path.join(os.path.dirname(os.path.dirname(report["files"][name])), name)))
            + (["threadpoolctl"] if os.path.exists(report["files"]["threadpoolctl"]) else []),
    }
    print("SM_REPORT " + json.dumps(report))
''')


@pytest.fixture(scope="module")
def blender_run(ext_venv, linux_zip, tmp_path_factory):
    """Run the install/bake/uninstall script once in the clean venv; return (report, output)."""
    tmp = tmp_path_factory.mktemp("blender-user")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "BLENDER_", "VIRTUAL_ENV"))}
    dirs = {name: tmp / name for name in ("home", "resources", "config", "extensions", "repo", "cache")}
    for d in dirs.values():
        d.mkdir()
    env.update({
        "HOME": str(dirs["home"]),
        "BLENDER_USER_RESOURCES": str(dirs["resources"]),
        "BLENDER_USER_CONFIG": str(dirs["config"]),
        "BLENDER_USER_EXTENSIONS": str(dirs["extensions"]),
        "STRAIN_MORPH_CACHE": str(dirs["cache"]),
        "SM_REPO_DIR": str(dirs["repo"]),
        "SM_ZIP": str(linux_zip),
    })
    script = tmp / "install_test.py"
    script.write_text(BLENDER_SCRIPT)
    proc = subprocess.run([str(_venv_python(ext_venv)), str(script)], capture_output=True, text=True,
                          env=env, cwd=tmp, timeout=600)
    output = proc.stdout + proc.stderr
    lines = [line for line in proc.stdout.splitlines() if line.startswith("SM_REPORT ")]
    assert proc.returncode == 0 and lines, f"Blender script failed (exit {proc.returncode}):\n{output[-6000:]}"
    return json.loads(lines[-1][len("SM_REPORT "):]), output


def _under(path: str, root: str) -> bool:
    return os.path.realpath(path).startswith(os.path.realpath(root) + os.sep)


def test_install_enables_and_uses_bundled_wheels(blender_run, target):
    report, output = blender_run
    assert report["before"] == {"scipy": False, "pytetwild": False, "threadpoolctl": False,
                                "cvxopt": False, "types": []}
    assert report["install"] == ["FINISHED"], output[-3000:]
    assert report["enabled"] and report["in_sys_modules"]
    # Blender extracts the extension's wheels under <extensions>/.local/lib/pythonX.Y/site-packages.
    site = os.path.join(report["extensions_dir"], ".local")
    for name in ("scipy", "pytetwild", "threadpoolctl", "cvxopt"):
        assert _under(report["files"][name], site), f"{name} came from {report['files'][name]}, not {site}"
    assert report["cholesky"]  # the engine factors with CHOLMOD from the bundled cvxopt
    assert report["cholesky_child"] < 1e-12  # and in a child process, with the same wheels
    # numpy is Blender's own, never bundled.
    assert not _under(report["files"]["numpy"], report["extensions_dir"])
    locked_scipy = {w["version"] for w in fetch_wheels.read_lock()["wheel"]
                    if w["name"] == "scipy" and w["target"] == target["name"]}
    assert {report["versions"]["scipy"]} == locked_scipy
    assert "STRAIN_MORPH_OT_bake" in report["registered"]["types"]
    assert "bake" in report["registered"]["ops"]
    assert report["object_props"]


def test_bake_through_installed_operator(blender_run):
    report, output = blender_run
    bake = report["bake"]
    assert bake, "the installed add-on has no strain_morph.bake operator"
    assert bake["result"] == ["FINISHED"], bake.get("traceback") or output[-4000:]
    assert len(bake["keys"]) == bake["frames"], output[-4000:]
    assert bake["finite"]
    # Frame 0 is the source and the last frame the target, up to the solver's tolerance,
    # here taken as 1% of the mesh size.
    assert bake["first_vs_source"] < 1e-2
    assert bake["last_vs_target"] < 1e-2


def test_disable_and_uninstall_leave_nothing_registered(blender_run):
    report, _ = blender_run
    if report["blender"].split()[0] == "4.2.0":
        # Blender 4.2.0 removes unused extension wheels only later (4.2.23 does it at once).
        report["after"]["wheel_packages_left"] = []
    assert report["after_disable"] == {
        "enabled": False, "types": [], "ops": [], "object_props": False, "scene_props": False,
    }
    assert report["reenabled"] == {"enabled": True, "types": report["registered"]["types"]}
    assert report["uninstall"] == ["FINISHED"]
    assert report["after"] == {
        "enabled": False, "modules": [], "types": [], "ops": [],
        "object_props": False, "scene_props": False, "package_dir_exists": False,
        "wheel_packages_left": [],
    }
