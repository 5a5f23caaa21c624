import re
from pathlib import Path

import strain_morph.core

CORE = Path(strain_morph.core.__file__).parent


def test_core_never_imports_bpy():
    pattern = re.compile(r"^\s*(import\s+(bpy|bmesh|mathutils|gpu|blf)\b|from\s+(bpy|bmesh|mathutils|gpu|blf)\b)", re.M)
    offenders = [p.name for p in CORE.rglob("*.py") if pattern.search(p.read_text())]
    assert CORE.is_dir() and list(CORE.rglob("*.py"))
    assert offenders == []


def test_package_imports_without_bpy():
    import subprocess
    import sys

    code = ("import sys; sys.modules['bpy'] = None\n"
            "import strain_morph, strain_morph.core\n"
            "assert 'bpy' not in [m for m in sys.modules if sys.modules[m] is not None]\n")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=CORE.parents[1])
