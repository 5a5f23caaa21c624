"""From tet-mesh frames back to the surface (strain_morph/core/map_back.py)."""

import numpy as np
import pytest

from strain_morph.core.embedding import apply_embedding, embed_points
from strain_morph.core.map_back import SurfaceMapper
from strain_morph.core.meshes import bend, boundary_faces, box_tets, orient_tets
from strain_morph.core.splines import KeySpline
from strain_morph.core.surface_layer import enclosed_volume


def _bar():
    """A tet bar (4 x 1 x 1), a finer surface of a bar inside it, and that surface bent by
    90 degrees and thickened by a tenth, which the tets do not follow (the target)."""
    P, T = box_tets((8, 2, 2), (4.0, 1.0, 1.0))
    T = orient_tets(P, T)
    S, ST = box_tets((16, 4, 4), (3.6, 0.8, 0.8))
    faces = boundary_faces(orient_tets(S, ST))
    S = S + [0.2, 0.1, 0.1]
    used = np.unique(faces)
    remap = np.full(len(S), -1)
    remap[used] = np.arange(len(used))
    S, faces = S[used], remap[faces]
    thick = S.copy()
    thick[:, 1:] = 0.5 + 1.1 * (S[:, 1:] - 0.5)
    return P, T, S, faces, bend(thick, np.pi / 2)


@pytest.mark.parametrize("t", [0.25, 0.5, 0.8])
def test_the_surface_encloses_the_tets_volume_and_the_residuals_share(t):
    """Part way the surface encloses what the tets carry (the embedded surface, moved by each
    tet's affine map) plus t times what they leave out at the target, not the volume of the
    rigidly carried residual."""
    P, T, S, faces, target = _bar()
    fitted = bend(P, np.pi / 2)
    embedding = embed_points(S, P, T)
    mapper = SurfaceMapper([S, target], faces, (P, T, [P, fitted]), embedding, [t], 4.0,
                           KeySpline([0.0, 1.0]))
    frame = bend(P, t * np.pi / 2)
    mapper.map(0, frame)
    x = mapper.finish()[0]
    carried = enclosed_volume(apply_embedding(*embedding, T, frame), faces)
    left_out = enclosed_volume(target, faces) - enclosed_volume(apply_embedding(*embedding, T, fitted), faces)
    assert left_out > 0.1 * enclosed_volume(S, faces)  # the test has a residual volume
    assert enclosed_volume(x, faces) == pytest.approx(carried + t * left_out, rel=1e-4)


@pytest.mark.parametrize("t", [0.25, 0.5, 0.8])
def test_with_linear_volume_the_surface_encloses_the_straight_line_between_the_keys(t):
    """``linear_volume``: the enclosed volume is (1 - t) V0 + t V1 of the two keys' own
    volumes, whatever the tets carry (here 10% more volume at the target than the tets)."""
    P, T, S, faces, target = _bar()
    fitted = bend(P, np.pi / 2)
    embedding = embed_points(S, P, T)
    mapper = SurfaceMapper([S, target], faces, (P, T, [P, fitted]), embedding, [t], 4.0,
                           KeySpline([0.0, 1.0]), linear_volume=True)
    mapper.map(0, bend(P, t * np.pi / 2))
    x = mapper.finish()[0]
    line = (1 - t) * enclosed_volume(S, faces) + t * enclosed_volume(target, faces)
    assert enclosed_volume(x, faces) == pytest.approx(line, rel=2e-6)
    carried = enclosed_volume(apply_embedding(*embedding, T, bend(P, t * np.pi / 2)), faces)
    assert abs(carried - line) > 1e-3 * line     # not what the tets carry


def test_an_open_surface_keeps_the_tets_volume_and_its_own_moves_with_it():
    """An open surface's enclosed volume changes by d . M / 3 when moved by d (M the sum of
    its area vectors), so it is not its own: ``closed_volume`` says so and the mapper keeps
    the tets' volume plus the residual's; a closed one's is its own."""
    from strain_morph.core.map_back import closed_volume

    P, T, S, faces, target = _bar()
    assert closed_volume(S, faces) and closed_volume(target, faces)
    top = S[faces][:, :, 2].min(axis=1) > S[:, 2].max() - 1e-9     # the lid
    lidless = faces[~top]
    x = S[lidless]
    M = 0.5 * np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]).sum(axis=0)
    d = np.array([0.3, -0.2, 0.5])
    moved = enclosed_volume(S + d, lidless) - enclosed_volume(S, lidless)
    assert moved == pytest.approx(d @ M / 3.0, rel=1e-9) and abs(moved) > 1e-3
    assert not closed_volume(S, lidless)
    mapper = SurfaceMapper([S, target], lidless, (P, T, [P, bend(P, np.pi / 2)]),
                           embed_points(S, P, T), [0.5], 4.0, KeySpline([0.0, 1.0]),
                           linear_volume=True)
    assert mapper.key_volume is None
