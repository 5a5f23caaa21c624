import numpy as np

from strain_morph.core.weld import Weld


def test_nothing_to_weld_leaves_the_surface_as_it_is():
    P = np.random.default_rng(0).normal(size=(6, 3))
    F = np.array([[0, 1, 2], [2, 3, 4], [4, 5, 0]])
    w = Weld([P, 2 * P], F)
    assert not w.any
    assert np.array_equal(w.keys[1], 2 * P - w.centre)
    assert np.array_equal(w.faces, F) and np.array_equal(w.index, np.arange(6))
    assert w.welded((0, 3, 5)) == (0, 3, 5) and w.original((0, 3, 5)) == (0, 3, 5)


def test_copies_in_every_key_become_one_vertex():
    rng = np.random.default_rng(1)
    P = rng.normal(size=(5, 3))
    Q = rng.normal(size=(5, 3))
    # vertex 5 copies 1 in both keys; vertex 6 copies 2 in the source only
    P2, Q2 = np.vstack([P, P[1], P[2]]), np.vstack([Q, Q[1], Q[2] + 1.0])
    F = np.array([[0, 1, 2], [5, 3, 4], [1, 5, 0], [6, 3, 0]])
    w = Weld([P2, Q2], F)
    assert w.any
    assert w.index[5] == w.index[1] and w.index[6] != w.index[2]
    assert len(w.keys[0]) == 6
    assert np.array_equal(w.first, [0, 1, 2, 3, 4, 6])      # numbered by their first copy
    for X, Xw in zip((P2, Q2), w.keys):
        assert np.array_equal(Xw[w.index], X - w.centre)     # every copy at its vertex
    # the triangle between two copies of one vertex had no area: dropped
    assert w.faces.tolist() == [[0, 1, 2], [1, 3, 4], [5, 3, 0]]
    assert w.welded((5, 6, 0)) == (1, 5, 0) and w.original((1, 5, 0)) == (1, 6, 0)
    frames = np.stack([w.keys[0], w.keys[1]])
    assert np.array_equal(w.unweld(frames, ((0, 0), (1, 1))), np.stack([P2, Q2]))


def test_the_keys_are_moved_to_the_source_s_centre_and_back():
    # far from the origin: the source's bounding box is centred on it, the frames moved back
    # and the keys' frames are the keys exactly
    rng = np.random.default_rng(2)
    P = rng.normal(size=(8, 3)) + [1e6, -3e5, 2e5]
    Q = P + rng.normal(size=(8, 3))
    w = Weld([P, Q], np.array([[0, 1, 2]]))
    np.testing.assert_allclose(w.keys[0].min(axis=0), -w.keys[0].max(axis=0), atol=1e-9)
    np.testing.assert_allclose(w.centre, 0.5 * (P.min(axis=0) + P.max(axis=0)))
    half = 0.5 * (w.keys[0] + w.keys[1])
    out = w.unweld(np.stack([w.keys[0], half, w.keys[1]]), ((0, 0), (2, 1)))
    assert np.array_equal(out[0], P) and np.array_equal(out[2], Q)
    np.testing.assert_allclose(out[1], 0.5 * (P + Q), rtol=0, atol=1e-9)
    np.testing.assert_allclose(w.moved_back(w.keys[1]), Q, rtol=0, atol=1e-9)
    still = np.zeros(8, bool)
    still[[2, 5]] = True                 # held at the source by the morph: there exactly
    out = w.unweld(np.stack([w.keys[0], half, w.keys[1]]), ((0, 0), (2, 1)), still)
    assert np.array_equal(out[1, still], P[still]) and np.array_equal(out[2], Q)
