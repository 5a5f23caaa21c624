"""Plot a morph through three keys: one tetrahedron's strain and the bar's speed over time,
stitched from two pairwise morphs against one sequence (``core.morph_tets_sequence``).

    python tools/sequence_figure.py [--out docs/sequence_curves.png]

The bar (16 x 2 x 2 cells) bends 0 -> 150 -> 180 degrees at key times 0, 0.25, 1 and on past
the last key to t = 1.2, with the default tangents and with ``tangents="monotone"``. Stitched: ``morph_tets(key 0 -> key 1)`` on [0, 0.25], then
``morph_tets(key 1 -> key 2)`` on [0.25, 1], held at the last key after it. Left: the six Green
strain components of the tet nearest the bar's tip (in the source's axes). Right: the mean
vertex speed. Prints the velocity jump at the interior key for both.
"""

import argparse
from pathlib import Path

import numpy as np

from strain_morph.core import morph_tets, morph_tets_sequence
from strain_morph.core.meshes import bend, box_tets
from strain_morph.core.strain import green_strain, signed_volumes

NAMES = ("eps_x", "eps_y", "eps_z", "gamma_yz", "gamma_zx", "gamma_xy")


def rigid_free_strain(rest, tets, frames):
    """Green strain (k, m, 6) of every frame relative to the rest shape (rotation-free)."""
    return np.stack([green_strain(rest, tets, X) for X in frames])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="docs/sequence_curves.png", help="the PNG written")
    args = parser.parse_args(argv)

    P, T = box_tets((16, 2, 2), (8.0, 1.0, 1.0))
    keys = [P, bend(P, np.radians(150)), bend(P, np.pi)]
    kt = np.array([0.0, 0.25, 1.0])
    times = np.unique(np.r_[np.round(np.linspace(0.0, 1.2, 97), 12), 0.25 - 1e-3, 0.25 + 1e-3])
    seq = morph_tets_sequence(P, T, keys, kt, times).frames
    mono = morph_tets_sequence(P, T, keys, kt, times, tangents="monotone").frames

    first = times <= kt[1]
    second = (times >= kt[1]) & (times <= kt[2])
    a = morph_tets(keys[0], T, keys[1], times[first] / kt[1]).frames
    b = morph_tets(keys[1], T, keys[2], (times[second] - kt[1]) / (kt[2] - kt[1])).frames
    stitched = np.concatenate([a, b[1:], np.repeat(b[-1:], np.sum(times > kt[2]), axis=0)])

    centres = P[T].mean(axis=1)
    tet = int(np.argmax(centres[:, 0] - np.abs(centres[:, 1] - 0.5) - np.abs(centres[:, 2] - 0.5)))
    e_seq = rigid_free_strain(P, T, seq)[:, tet]
    e_mono = rigid_free_strain(P, T, mono)[:, tet]
    e_st = rigid_free_strain(P, T, stitched)[:, tet]

    def speed(frames):
        v = np.diff(frames, axis=0) / np.diff(times)[:, None, None]
        return 0.5 * (times[1:] + times[:-1]), np.linalg.norm(v, axis=2).mean(axis=1)

    def jump(frames):
        i = int(np.flatnonzero(times == kt[1])[0])
        h = times[i] - times[i - 1]
        left = (frames[i] - frames[i - 1]) / h
        right = (frames[i + 1] - frames[i]) / (times[i + 1] - times[i])
        mean = 0.5 * (np.linalg.norm(left, axis=1).mean() + np.linalg.norm(right, axis=1).mean())
        return np.linalg.norm(left - right, axis=1).max() / mean

    sign = np.sign(signed_volumes(P, T))
    v0 = np.sum(signed_volumes(P, T) * sign)
    past = float(np.sum(signed_volumes(seq[-1], T) * sign) / v0 - 1)
    print(f"velocity jump at the key t = 0.25 (max over vertices / mean speed): "
          f"stitched {jump(stitched):.1%}, sequence {jump(seq):.1%}, "
          f"monotone sequence {jump(mono):.1%}")
    print(f"volume at t = 1.2 (past the last key): {past:+.2%}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.2))
    for c in range(6):
        line, = ax.plot(times, e_seq[:, c], lw=2, label=NAMES[c])
        ax.plot(times, e_st[:, c], lw=1, ls="--", color=line.get_color())
        ax.plot(times, e_mono[:, c], lw=1, ls=":", color=line.get_color())
    for k in kt:
        ax.axvline(k, color="0.7", lw=0.8)
        bx.axvline(k, color="0.7", lw=0.8)
    ax.set_title(f"strain of tet {tet}: one sequence (solid; dotted: monotone), "
                 "two pairwise morphs (dashed)", fontsize=9)
    ax.set_xlabel("t (keys at 0, 0.25, 1; past the last key to 1.2)")
    ax.legend(fontsize=8, ncol=2)
    ts, s_seq = speed(seq)
    _, s_st = speed(stitched)
    _, s_mono = speed(mono)
    bx.plot(ts, s_seq, lw=2, label=f"sequence (jump at the key {jump(seq):.0%})")
    bx.plot(ts, s_mono, lw=1, ls=":", label=f"sequence, monotone (jump {jump(mono):.0%})")
    bx.plot(ts, s_st, lw=1, ls="--", label=f"stitched pairs (jump {jump(stitched):.0%})")
    bx.set_title("mean vertex speed (keys at the grey lines)")
    bx.set_xlabel("t")
    bx.legend(fontsize=8)
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
