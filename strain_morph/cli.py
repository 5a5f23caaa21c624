"""Command line: morph one surface mesh into a consistent other (or through several) and write
the frames.

    python -m strain_morph SOURCE TARGET [TARGET ...] --frames N --out PATH [options]

See ``python -m strain_morph --help``. Errors print one line (``strain_morph: error: ...``) and
exit with status 1 (2 for bad arguments, 130 when interrupted).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from . import __version__
from . import core
from .core.tetrahedralize import DEFAULT_RESOLUTION

PROG = "strain_morph"

_DESCRIPTION = """\
Morph a surface mesh SOURCE into TARGET by strain-field interpolation (Yan, Hu and Martin
2007) and write the in-between frames. SOURCE and TARGET must be consistent: the same number of
vertices in the same order and the same faces (for example a mesh and an edited copy of it).
Formats read: OBJ, PLY, OFF, STL and others meshio knows; polygons are triangulated.
The volume is cut into the tetrahedra of a lattice of cubes at its own (coarse) resolution, the
same every time; with --mesher ftetwild fTetWild makes a tet mesh that follows the surface, which
takes seconds to tens of seconds on a first run. The contact search, fTetWild's tet mesh and the
target fit are cached (in $STRAIN_MORPH_CACHE or ~/.cache/strain_morph) and reused for the same
mesh and resolution.
With more than one TARGET the morph runs through all of them in turn as keys, at the times
--key-times, with a velocity that is continuous at every key (one morph, not a chain of pairs);
--end-time past the last key exaggerates the motion beyond it."""

_EPILOG = """\
output:
  PATH ending in .pc2    one point cache holding all frames, for Blender's Mesh Cache
                         modifier (add it to the SOURCE mesh imported with its vertex order kept,
                         e.g. from OBJ; frame k plays at the modifier's Frame Start + k - 1)
  PATH ending in .obj    an OBJ sequence PATH_0001.obj, PATH_0002.obj, ... (suffix dropped)
  existing directory or PATH ending in /
                         DIR/frame_0001.obj, DIR/frame_0002.obj, ...
  other PATH             PATH_0001.obj, ...
  Frame 1 is SOURCE (t = 0) and frame N is TARGET (t = 1), evenly spaced in time; with several
  TARGETs frame N is the last (or, with --end-time, that time), the keys at their --key-times.

examples:
  python -m strain_morph cat-5.off cat-0.off --frames 31 --out cat.pc2
  python -m strain_morph a.obj b.obj --frames 10 --out frames/ --interpolation length
  python -m strain_morph a.obj b.obj c.obj --key-times 0 0.3 1 --frames 41 --out abc.pc2
  python -m strain_morph a.obj b.obj --frames 25 --end-time 1.2 --out past.pc2
"""


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad command line in one line."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def build_parser():
    p = _Parser(prog=PROG, description=_DESCRIPTION, epilog=_EPILOG,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", metavar="SOURCE", help="the mesh at t = 0 (frame 1)")
    p.add_argument("targets", metavar="TARGET", nargs="+",
                   help="the mesh at t = 1 (last frame); same vertices and faces as SOURCE. "
                        "Several: the keys the morph passes through, in order")
    p.add_argument("--key-times", type=float, nargs="+", default=None, metavar="T",
                   help="the time of each mesh, SOURCE first, strictly increasing (default: "
                        "evenly spaced from 0 to 1); frames are evenly spaced from the first "
                        "to the last")
    p.add_argument("--tangents", choices=("smooth", "monotone"), default="smooth",
                   help="with several TARGETs, the velocity at a key: 'smooth' takes the slope "
                        "of the parabola through the key and its neighbours (zero where a "
                        "quantity turns back there); 'monotone' also limits it so that nothing "
                        "overshoots its keys between them, slowing down harder into a key that "
                        "comes early (default: smooth)")
    p.add_argument("--end-time", type=float, default=None, metavar="T",
                   help="time of the last frame (default: the last key's); later than the last "
                        "key continues the motion past it (e.g. 1.2 overshoots by a fifth)")
    p.add_argument("--frames", "-n", type=int, default=31, metavar="N",
                   help="number of frames written, SOURCE and TARGET included (at least 2; "
                        "default 31)")
    p.add_argument("--out", "-o", required=True, metavar="PATH",
                   help="where to write: a .pc2 file, or an OBJ sequence (see 'output' below)")
    p.add_argument("--format", choices=("obj", "pc2"), default=None,
                   help="output format; default: pc2 if PATH ends in .pc2, else obj")
    p.add_argument("--interpolation", choices=("linear", "length"), default="linear",
                   help="how each tetrahedron's strain goes from SOURCE to TARGET: 'linear' "
                        "changes the strain linearly in time (the paper's eq. 4); 'length' "
                        "changes lengths along the stretch axes linearly instead (eq. 20-22) "
                        "(default: linear)")
    p.add_argument("--rigid", choices=("slerp", "paper"), default="slerp",
                   help="how the overall rigid motion (of the frame of the anchors A, B, C) is "
                        "interpolated: 'slerp' rotates along the shortest path (quaternion "
                        "slerp), 'paper' interpolates axis, angles and translation as the "
                        "paper's eq. 9-12 (default: slerp)")
    p.add_argument("--volume", choices=("linear", "strain"), default="linear",
                   help="what each tetrahedron's volume does in between: 'linear' changes it at "
                        "a constant rate from SOURCE to TARGET, so the morph does not swell part "
                        "way; 'strain' takes the volume the interpolated strain implies (the "
                        "paper's shapes), where bending or curling parts swell part way "
                        "(default: linear)")
    p.add_argument("--anchors", type=int, nargs=3, metavar=("A", "B", "C"), default=None,
                   help="three SOURCE vertex indices (0-based) that fix the position and "
                        "orientation of the in-between frames; default: the least-squares "
                        "rigid motion of the vertices identical in both shapes, or of the whole "
                        "surface when none are")
    p.add_argument("--mesher", choices=core.MESHERS, default=core.DEFAULT_MESHER,
                   help="the volume mesh: 'lattice' cuts copies of lattice cubes (one per piece "
                        "of the shape inside a cube) into tetrahedra, the same every time; "
                        "'ftetwild' makes a tet mesh whose boundary follows the surface, slower "
                        f"and different each time (default: {core.DEFAULT_MESHER})")
    p.add_argument("--resolution", type=float, default=None, metavar="R",
                   help="lattice cubes (or fTetWild's tetrahedron edges) along the bounding-box "
                        "diagonal of SOURCE: higher "
                        "is finer, slower and follows thin parts better (default "
                        f"{DEFAULT_RESOLUTION:g}, i.e. edges about "
                        f"{100 / DEFAULT_RESOLUTION:g}%% of the object's size)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    return p


class ProgressBar:
    """A one-line progress bar on a stream (stderr); redrawn at most every 0.1 s."""

    def __init__(self, stream=None, width=30):
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.last_draw = 0.0
        self.last_line = ""
        self.last_percent = -1

    def __call__(self, fraction, message=""):
        fraction = min(max(float(fraction), 0.0), 1.0)
        now = time.monotonic()
        percent = int(fraction * 100)
        if self.tty:
            if now - self.last_draw < 0.1 and fraction < 1.0:
                return
            filled = int(round(fraction * self.width))
            line = f"[{'#' * filled}{'.' * (self.width - filled)}] {percent:3d}% {message}"
            pad = max(0, len(self.last_line) - len(line))
            self.stream.write("\r" + line + " " * pad)
            self.last_line = line
        else:
            # not a terminal (a log file): a line every 10 percent
            if percent // 10 == self.last_percent // 10 and fraction < 1.0:
                return
            self.stream.write(f"{percent:3d}% {message}\n")
            self.last_percent = percent
        self.stream.flush()
        self.last_draw = now

    def close(self):
        if self.tty and self.last_line:
            self.stream.write("\n")
            self.stream.flush()


def obj_sequence_paths(out, count):
    """The OBJ file names for ``count`` frames written to ``out`` (see the --help epilog)."""
    out_s = str(out)
    width = max(4, len(str(count)))
    if out_s.endswith(("/", "\\")) or Path(out_s).is_dir():
        base = Path(out_s) / "frame"
    elif out_s.lower().endswith(".obj"):
        base = Path(out_s[:-4])
    else:
        base = Path(out_s)
    return [base.parent / f"{base.name}_{i:0{width}d}.obj" for i in range(1, count + 1)]


def _check_consistent(source_name, name, source, faces, target, target_faces):
    """MorphError unless ``target`` has the vertex count and faces of ``source``."""
    if len(source) != len(target):
        raise core.MorphError(f"{source_name} has {len(source)} vertices but {name} has "
                              f"{len(target)}: the meshes must be consistent (same vertices "
                              "in the same order)")
    if faces.shape != target_faces.shape or not np.array_equal(faces, target_faces):
        if faces.shape != target_faces.shape:
            detail = f"{len(faces)} and {len(target_faces)} triangles"
        else:
            first = int(np.flatnonzero((faces != target_faces).any(axis=1))[0])
            detail = (f"triangle {first} is {faces[first].tolist()} in SOURCE and "
                      f"{target_faces[first].tolist()} in {name}")
        raise core.MorphError(f"{source_name} and {name} have different faces "
                              f"({detail}): the meshes must be consistent")


def run(args, stderr=None):
    """Do the work for parsed ``args``; raises on errors. Returns the list of files written."""
    from . import io as mesh_io

    stderr = stderr if stderr is not None else sys.stderr
    if args.frames < 2:
        raise core.MorphError(f"--frames must be at least 2 (source and target), got "
                              f"{args.frames}")
    count = 1 + len(args.targets)
    key_times = np.linspace(0.0, 1.0, count) if args.key_times is None else \
        np.asarray(args.key_times, float)
    if len(key_times) != count:
        raise core.MorphError(f"--key-times gives {len(key_times)} times for {count} meshes; "
                              "give one time per mesh, SOURCE first")
    if not np.all(np.isfinite(key_times)) or np.any(np.diff(key_times) <= 0):
        raise core.MorphError("--key-times must be finite and strictly increasing")
    end = key_times[-1] if args.end_time is None else float(args.end_time)
    if not (np.isfinite(end) and end > key_times[0]):
        raise core.MorphError(f"--end-time {end:g} must come after the first key time "
                              f"{key_times[0]:g}")
    fmt = args.format or ("pc2" if args.out.lower().endswith(".pc2") else "obj")
    # check where the output goes before the (long) work
    written = [Path(args.out)] if fmt == "pc2" else obj_sequence_paths(args.out, args.frames)
    parent = written[0].parent
    if fmt == "obj" and str(args.out).endswith(("/", "\\")):
        parent.mkdir(parents=True, exist_ok=True)
    if not parent.is_dir():
        raise FileNotFoundError(f"{parent}: no such directory for the output")
    source, faces = mesh_io.read_mesh(args.source)
    keys = [source]
    for name in args.targets:
        target, target_faces = mesh_io.read_mesh(name)
        _check_consistent(args.source, name, source, faces, target, target_faces)
        keys.append(target)
    times = np.linspace(key_times[0], end, args.frames)
    bar = None if args.quiet else ProgressBar(stderr)
    options = dict(anchors=tuple(args.anchors) if args.anchors else None,
                   interpolation=args.interpolation, rigid=args.rigid, volume=args.volume,
                   resolution=args.resolution, mesher=args.mesher, progress=bar)
    try:
        if len(keys) == 2:
            span = key_times[1] - key_times[0]
            times = (times - key_times[0]) / span
            times[-1] = (end - key_times[0]) / span
            result = core.morph_surface(source, keys[1], faces, times, **options)
        else:
            result = core.morph_sequence(keys, faces, key_times, times, tangents=args.tangents,
                                         **options)
    finally:
        if bar is not None:
            bar.close()
    frames = np.asarray(result.frames)
    for w in result.warnings:
        stderr.write(f"{PROG}: warning: {w}\n")
    if fmt == "pc2":
        mesh_io.write_pc2(written[0], frames)
    else:
        for path, frame in zip(written, frames):
            mesh_io.write_obj(path, frame, faces)
    return written


def main(argv=None):
    """Entry point of ``python -m strain_morph`` and the ``strain-morph`` script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        written = run(args)
    except KeyboardInterrupt:
        sys.stderr.write(f"\n{PROG}: interrupted\n")
        return 130
    except core.Cancelled:
        sys.stderr.write(f"{PROG}: cancelled\n")
        return 130
    except FileNotFoundError as exc:
        msg = exc.strerror and exc.filename and f"{exc.filename}: {exc.strerror}" or str(exc)
        sys.stderr.write(f"{PROG}: error: {msg}\n")
        return 1
    except (core.MorphError, OSError) as exc:
        text = " ".join(str(exc).split())
        sys.stderr.write(f"{PROG}: error: {text}\n")
        return 1
    if not args.quiet:
        sys.stderr.write(f"{PROG}: wrote {len(written)} file(s): {written[0]}"
                         + (f" ... {written[-1]}" if len(written) > 1 else "") + "\n")
    return 0
