import os
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# Tests see a fresh machine: tet meshes are cached in a directory of this test session only
# (shared by its tests, so one mesh is built once), never in the user's ~/.cache.
if "STRAIN_MORPH_TEST_KEEP_CACHE" not in os.environ:
    os.environ["STRAIN_MORPH_CACHE"] = tempfile.mkdtemp(prefix="strain_morph_test_cache_")


@pytest.fixture
def shared_data():
    """Path of ../shared/data; skips the test when it is absent."""
    data = SHARED / "data"
    if not data.is_dir():
        pytest.skip("../shared/data is not available")
    return data
