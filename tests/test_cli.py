"""Command line: arguments, outputs (OBJ sequence, PC2) read back, errors as one line."""

import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import strain_morph.core
from strain_morph import cli
from strain_morph.core import MorphError
from strain_morph.io import read_mesh, read_pc2, write_obj

pytest.importorskip("meshio")

REPO = Path(__file__).resolve().parents[1]


# a closed box [0, 2] x [0, 1] x [0, 1], triangles facing outwards
BOX_POINTS = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0],
                       [0, 0, 1], [2, 0, 1], [2, 1, 1], [0, 1, 1]], float)
BOX_FACES = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                      [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]])


@pytest.fixture
def pair(tmp_path):
    src, faces = BOX_POINTS, BOX_FACES
    tgt = src * [1.0, 1.0, 1.5] + [0.0, 0.0, 0.25]
    write_obj(tmp_path / "src.obj", src, faces)
    write_obj(tmp_path / "tgt.obj", tgt, faces)
    return tmp_path / "src.obj", tmp_path / "tgt.obj", src, tgt, faces


@pytest.fixture
def fake_morph(monkeypatch):
    """morph_surface replaced by linear blending; records its arguments."""
    calls = []

    def fake(source, target, faces, times, *, progress=None, **kwargs):
        calls.append(dict(source=source, target=target, faces=faces, times=times, **kwargs))
        for i, _ in enumerate(times):
            if progress is not None:
                progress((i + 1) / len(times), f"frame {i + 1}")
        frames = (1 - times)[:, None, None] * source + times[:, None, None] * target
        return SimpleNamespace(times=times, frames=frames, warnings=["a note"])

    monkeypatch.setattr(strain_morph.core, "morph_surface", fake)
    return calls


def run_main(args, capsys):
    code = cli.main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_obj_sequence_with_fake_morph(pair, tmp_path, fake_morph, capsys):
    s, t, src, tgt, faces = pair
    code, out, err = run_main([s, t, "--frames", 5, "--out", tmp_path / "seq.obj"], capsys)
    assert code == 0, err
    files = sorted(tmp_path.glob("seq_*.obj"))
    assert [f.name for f in files] == [f"seq_{i:04d}.obj" for i in range(1, 6)]
    np.testing.assert_array_equal(fake_morph[0]["times"], np.linspace(0, 1, 5))
    for k, f in enumerate(files):
        p, fc = read_mesh(f)
        np.testing.assert_array_equal(fc, faces)
        tk = k / 4
        np.testing.assert_allclose(p, (1 - tk) * src + tk * tgt, rtol=1e-8, atol=1e-12)
    assert "%" in err and "warning: a note" in err
    assert out == ""


def test_pc2_with_fake_morph(pair, tmp_path, fake_morph, capsys):
    s, t, src, tgt, _ = pair
    code, _, err = run_main([s, t, "--frames", 4, "--out", tmp_path / "m.pc2", "-q"], capsys)
    assert code == 0, err
    frames = read_pc2(tmp_path / "m.pc2")
    tt = np.linspace(0, 1, 4)[:, None, None]
    np.testing.assert_allclose(frames, (1 - tt) * src + tt * tgt, rtol=1e-6, atol=1e-6)
    assert err == "strain_morph: warning: a note\n"   # --quiet: warnings only, no bar


def test_options_are_passed_through(pair, tmp_path, fake_morph, capsys):
    s, t, *_ = pair
    code, _, err = run_main([s, t, "--frames", 2, "--out", tmp_path / "x.pc2",
                             "--interpolation", "length", "--rigid", "paper",
                             "--volume", "strain", "--mesher", "ftetwild",
                             "--anchors", 0, 3, 5, "--resolution", 12.5, "-q"], capsys)
    assert code == 0, err
    call = fake_morph[0]
    assert call["interpolation"] == "length" and call["rigid"] == "paper"
    assert call["volume"] == "strain" and call["mesher"] == "ftetwild"
    assert call["anchors"] == (0, 3, 5) and call["resolution"] == 12.5
    # no interface waits on the command line: the solver keeps its own options (no bound on
    # CHOLMOD's factorizations)
    assert "solver_options" not in call
    code, *_ = run_main([s, t, "--out", tmp_path / "y.pc2", "-q"], capsys)
    call = fake_morph[1]
    assert call["interpolation"] == "linear" and call["rigid"] == "slerp"
    assert call["volume"] == "linear" and call["mesher"] == strain_morph.core.DEFAULT_MESHER == "lattice"
    assert call["anchors"] is None and call["resolution"] is None
    assert len(call["times"]) == 31


def test_output_naming(tmp_path, pair, fake_morph, capsys):
    s, t, *_ = pair
    (tmp_path / "dir").mkdir()
    assert run_main([s, t, "-n", 2, "-o", tmp_path / "dir", "-q"], capsys)[0] == 0
    assert sorted(p.name for p in (tmp_path / "dir").iterdir()) == ["frame_0001.obj",
                                                                   "frame_0002.obj"]
    assert run_main([s, t, "-n", 2, "-o", str(tmp_path / "new") + "/", "-q"], capsys)[0] == 0
    assert (tmp_path / "new" / "frame_0002.obj").is_file()
    assert run_main([s, t, "-n", 2, "-o", tmp_path / "plain", "-q"], capsys)[0] == 0
    assert (tmp_path / "plain_0001.obj").is_file()
    assert run_main([s, t, "-n", 2, "-o", tmp_path / "c.bin", "--format", "pc2", "-q"],
                    capsys)[0] == 0
    assert read_pc2(tmp_path / "c.bin").shape[0] == 2
    names = cli.obj_sequence_paths("a.obj", 10000)
    assert names[0].name == "a_00001.obj" and len(names) == 10000


def test_help_explains_every_option(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for opt in ("--frames", "--out", "--format", "--interpolation", "--rigid", "--volume",
                "--anchors", "--resolution", "--mesher", "ftetwild", "--quiet", "SOURCE", "TARGET", ".pc2", "Mesh Cache",
                "linear", "length", "slerp", "paper", "strain", "STRAIN_MORPH_CACHE"):
        assert opt in text, opt


@pytest.mark.parametrize("args", [
    [],                                                   # nothing
    ["a.obj", "b.obj"],                                   # no --out
    ["a.obj", "b.obj", "--out", "x.pc2", "--frames", "many"],
    ["a.obj", "b.obj", "--out", "x.pc2", "--interpolation", "cubic"],
    ["a.obj", "b.obj", "--out", "x.pc2", "--volume", "swell"],
    ["a.obj", "b.obj", "--out", "x.pc2", "--mesher", "voxels"],
    ["a.obj", "b.obj", "--out", "x.pc2", "--anchors", "1", "2"],
    ["a.obj", "b.obj", "--out", "x.pc2", "--format", "fbx"],
])
def test_bad_arguments_exit_2_with_one_line(args, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(args)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("strain_morph: error:")


def test_errors_exit_1_with_one_line(pair, tmp_path, fake_morph, capsys):
    s, t, src, tgt, faces = pair
    cases = []
    cases.append([tmp_path / "missing.obj", t, "-o", tmp_path / "o.pc2"])
    cases.append([s, t, "-o", tmp_path / "o.pc2", "--frames", 1])
    fewer = tmp_path / "fewer.obj"
    write_obj(fewer, tgt[:-1], faces[faces.max(1) < len(tgt) - 1])
    cases.append([s, fewer, "-o", tmp_path / "o.pc2"])
    other = tmp_path / "other.obj"
    write_obj(other, tgt, faces[:, [0, 2, 1]])
    cases.append([s, other, "-o", tmp_path / "o.pc2"])
    cases.append([s, t, "-o", tmp_path / "no" / "such" / "dir" / "o.pc2"])
    cases.append([s, t, "-o", tmp_path / "no" / "such" / "seq.obj"])
    garbage = tmp_path / "garbage.off"
    garbage.write_text("this is not a mesh\n")
    cases.append([garbage, t, "-o", tmp_path / "o.pc2"])
    for args in cases:
        code, out, err = run_main(args, capsys)
        assert code == 1, args
        assert err.count("\n") == 1 and err.startswith("strain_morph: error:"), err
    assert not fake_morph                 # every one of these is caught before the solve


def test_morph_error_from_the_engine_is_one_line(pair, tmp_path, monkeypatch, capsys):
    s, t, *_ = pair

    def failing(*args, **kwargs):
        raise MorphError("anchors 0, 1, 2 are collinear;\n pick three vertices not on a line")

    monkeypatch.setattr(strain_morph.core, "morph_surface", failing)
    code, _, err = run_main([s, t, "-o", tmp_path / "o.pc2", "-q"], capsys)
    assert code == 1
    assert err == ("strain_morph: error: anchors 0, 1, 2 are collinear; pick three vertices "
                   "not on a line\n")


def test_progress_bar_on_a_terminal():
    class Tty:
        def __init__(self):
            self.text = ""

        def isatty(self):
            return True

        def write(self, s):
            self.text += s

        def flush(self):
            pass

    stream = Tty()
    bar = cli.ProgressBar(stream, width=10)
    bar(0.0, "start")
    bar(0.5, "half")           # within 0.1 s: skipped
    bar(1.0, "done")           # the end is always drawn
    bar.close()
    assert stream.text.startswith("\r[..........]   0% start")
    assert "\r[##########] 100% done" in stream.text and "half" not in stream.text
    assert stream.text.endswith("\n")


# ---------------------------------------------------------------------------------------------
# end to end with the real engine, in a separate process as a user runs it


def run_cli(args, tmp_path):
    env = dict(os.environ, STRAIN_MORPH_CACHE=str(tmp_path / "cache"),
               PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "strain_morph", *map(str, args)],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)


def test_end_to_end_real_engine_both_formats(pair, tmp_path):
    s, t, src, tgt, faces = pair
    r = run_cli([s, t, "--frames", 3, "--out", tmp_path / "e2e.pc2", "--resolution", 6],
                tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout == ""
    frames = read_pc2(tmp_path / "e2e.pc2")
    diag = np.linalg.norm(src.max(0) - src.min(0))
    assert frames.shape == (3, len(src), 3)
    # endpoints exact (float32 storage)
    assert np.abs(frames[0] - src).max() <= 1e-6 * diag
    assert np.abs(frames[-1] - tgt).max() <= 1e-6 * diag
    # a stretch along z: the middle frame lies between source and target heights
    z_mid = frames[1][:, 2]
    assert (z_mid.max() - z_mid.min()) > 1.0 and (z_mid.max() - z_mid.min()) < 1.5

    r = run_cli([s, t, "--frames", 3, "--out", tmp_path / "e2e.obj", "--resolution", 6],
                tmp_path)
    assert r.returncode == 0, r.stderr
    objs = sorted(tmp_path.glob("e2e_*.obj"))
    assert len(objs) == 3
    for k, f in enumerate(objs):
        p, fc = read_mesh(f)
        np.testing.assert_array_equal(fc, faces)
        # the second run reuses the cached tet mesh, so its frames equal the first run's
        np.testing.assert_allclose(p, frames[k], rtol=0, atol=1e-6 * diag)


def test_end_to_end_inconsistent_meshes(pair, tmp_path):
    s, *_ = pair
    other = tmp_path / "other.obj"
    write_obj(other, np.vstack([BOX_POINTS, [[1, 0.5, 1.5]]]), BOX_FACES)
    r = run_cli([s, other, "--frames", 3, "--out", tmp_path / "x.pc2"], tmp_path)
    assert r.returncode == 1
    assert r.stderr.count("\n") == 1 and "vertices" in r.stderr


# ---------------------------------------------------------------------------------------------
# several targets: one morph through all of them


@pytest.fixture
def fake_sequence(monkeypatch):
    """morph_sequence replaced by piecewise linear blending; records its arguments."""
    calls = []

    def fake(keys, faces, key_times, times, *, progress=None, **kwargs):
        calls.append(dict(keys=keys, faces=faces, key_times=key_times, times=times, **kwargs))
        keys = np.asarray(keys)
        frames = np.stack([np.stack([np.interp(t, key_times, keys[:, v, d])
                                     for v in range(keys.shape[1]) for d in range(3)]).reshape(-1, 3)
                           for t in times])
        return SimpleNamespace(times=times, frames=frames, warnings=[])

    monkeypatch.setattr(strain_morph.core, "morph_sequence", fake)
    return calls


def test_three_meshes_with_key_times_make_one_sequence(pair, tmp_path, fake_sequence, capsys):
    s, t, src, tgt, faces = pair
    mid = tmp_path / "mid.obj"
    write_obj(mid, src * [1.0, 1.2, 1.0], faces)
    code, _, err = run_main([s, mid, t, "--key-times", 0, 0.3, 1, "--frames", 11,
                             "--out", tmp_path / "abc.pc2", "-q", "--interpolation", "length"],
                            capsys)
    assert code == 0, err
    call, = fake_sequence
    assert len(call["keys"]) == 3 and call["key_times"].tolist() == [0.0, 0.3, 1.0]
    np.testing.assert_allclose(call["times"], np.linspace(0, 1, 11))
    assert call["interpolation"] == "length" and call["tangents"] == "smooth"
    assert call["volume"] == "linear"
    frames = read_pc2(tmp_path / "abc.pc2")
    assert frames.shape == (11, len(src), 3)
    np.testing.assert_allclose(frames[-1], tgt, atol=1e-6)
    # past the last key
    code, _, err = run_main([s, mid, t, "--frames", 5, "--end-time", 1.2, "--tangents",
                             "monotone", "--out", tmp_path / "past.pc2", "-q"], capsys)
    assert code == 0, err
    np.testing.assert_allclose(fake_sequence[-1]["times"], np.linspace(0, 1.2, 5))
    np.testing.assert_allclose(fake_sequence[-1]["key_times"], [0.0, 0.5, 1.0])
    assert fake_sequence[-1]["tangents"] == "monotone"


def test_two_meshes_past_the_target_and_on_their_own_key_times(pair, tmp_path, fake_morph, capsys):
    s, t, *_ = pair
    assert run_main([s, t, "-n", 3, "--end-time", 1.5, "-o", tmp_path / "x.pc2", "-q"],
                    capsys)[0] == 0
    assert fake_morph[-1]["times"].tolist() == [0.0, 0.75, 1.5]
    assert run_main([s, t, "-n", 3, "--key-times", 2, 4, "-o", tmp_path / "y.pc2", "-q"],
                    capsys)[0] == 0
    assert fake_morph[-1]["times"].tolist() == [0.0, 0.5, 1.0]


@pytest.mark.parametrize("extra,message", [
    (["--key-times", "0", "1"], "2 times for 3 meshes"),
    (["--key-times", "0", "0.5", "0.5"], "strictly increasing"),
    (["--key-times", "0", "nan", "1"], "strictly increasing"),
    (["--end-time", "-1"], "--end-time"),
])
def test_bad_key_times_are_one_line_before_any_work(pair, tmp_path, fake_sequence, capsys, extra,
                                                     message):
    s, t, *_ = pair
    code, _, err = run_main([s, t, t, "-o", tmp_path / "o.pc2", "-q", *extra], capsys)
    assert code == 1 and err.count("\n") == 1 and message in err, err
    assert not fake_sequence


def test_end_to_end_three_keys(pair, tmp_path):
    s, t, src, tgt, faces = pair
    mid = tmp_path / "mid.obj"
    write_obj(mid, src * [1.0, 1.0, 1.25] + [0.0, 0.0, 0.1], faces)
    r = run_cli([s, mid, t, "--key-times", 0, 0.3, 1, "--frames", 11, "--out",
                 tmp_path / "abc.pc2", "--resolution", 6], tmp_path)
    assert r.returncode == 0, r.stderr
    frames = read_pc2(tmp_path / "abc.pc2")
    diag = np.linalg.norm(src.max(0) - src.min(0))
    assert frames.shape == (11, len(src), 3)
    assert np.abs(frames[0] - src).max() <= 1e-6 * diag
    assert np.abs(frames[-1] - tgt).max() <= 1e-6 * diag
    m = read_mesh(mid)[0]
    assert np.abs(frames[3] - m).max() <= 1e-6 * diag  # t = 0.3 is the middle key
