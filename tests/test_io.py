"""strain_morph.io: reading OBJ/PLY/OFF (polygons fan-triangulated), writing OBJ and PC2."""

import struct
from pathlib import Path

import numpy as np
import pytest

from strain_morph.core import MorphError
from strain_morph.io import read_mesh, read_pc2, write_obj, write_pc2

meshio = pytest.importorskip("meshio")

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"

POINTS = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 1.5, 0.25],
                   [2, 0, 0], [2, 1, 0.5]], float)


def test_obj_polygons_fan_triangulated_in_file_order(tmp_path):
    path = tmp_path / "m.obj"
    path.write_text("# test\n"
                    + "".join(f"v {x} {y} {z}\n" for x, y, z in POINTS)
                    + "vn 0 0 1\nvt 0 0\nvt 1 0\n"     # counts differ from v, as Blender writes
                    + "o thing\nusemtl skin\ns off\n"
                    + "f 1//1 2//1 3//1 4//1\n"          # quad
                    + "f 4 3 5\n"                        # triangle
                    + "f 2/1/1 6/2/1 7/1/1 3/2/1 5/1/1\n")   # pentagon
    pts, faces = read_mesh(path)
    np.testing.assert_array_equal(pts, POINTS)
    assert faces.dtype == np.int64
    np.testing.assert_array_equal(faces, [[0, 1, 2], [0, 2, 3], [3, 2, 4],
                                          [1, 5, 6], [1, 6, 2], [1, 2, 4]])


def test_obj_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(30, 3)) * 10
    faces = rng.integers(0, 30, (40, 3))
    write_obj(tmp_path / "a.obj", pts, faces)
    p2, f2 = read_mesh(tmp_path / "a.obj")
    np.testing.assert_allclose(p2, pts, rtol=1e-8, atol=1e-12)     # 9 significant digits
    np.testing.assert_array_equal(f2, faces)
    assert not list(tmp_path.glob("*.part"))


@pytest.mark.parametrize("suffix", [".ply", ".off", ".stl"])
def test_other_formats_through_meshio(tmp_path, suffix):
    faces = np.array([[0, 1, 2], [0, 2, 3], [3, 2, 4], [1, 5, 6]])
    path = tmp_path / f"m{suffix}"
    meshio.write(path, meshio.Mesh(POINTS, [("triangle", faces)]))
    pts, f = read_mesh(path)
    if suffix == ".stl":      # STL stores triangles, not shared vertices: compare geometry
        np.testing.assert_allclose(pts[f], POINTS[faces], atol=1e-6)
    else:
        np.testing.assert_allclose(pts, POINTS, atol=1e-12)
        np.testing.assert_array_equal(f, faces)


def test_ply_quads(tmp_path):
    path = tmp_path / "q.ply"
    quads = np.array([[0, 1, 2, 3]])
    meshio.write(path, meshio.Mesh(POINTS[:4], [("quad", quads)]), binary=False)
    _, f = read_mesh(path)
    np.testing.assert_array_equal(f, [[0, 1, 2], [0, 2, 3]])


def test_off_with_polygons_comments_and_colours(tmp_path):
    """meshio reads only triangle OFF files; these are read by the small fallback reader."""
    path = tmp_path / "poly.off"
    path.write_text("OFF\n# a comment\n7 3 0\n"
                    + "".join(f"{x} {y} {z}\n" for x, y, z in POINTS)
                    + "4 0 1 2 3 255 0 0\n3 3 2 4\n5 1 5 6 2 4\n")
    with open(path) as fh, pytest.raises(meshio.ReadError, match="triangular"):
        meshio.read(fh, file_format="off")   # why the fallback exists
    pts, faces = read_mesh(path)
    np.testing.assert_array_equal(pts, POINTS)
    np.testing.assert_array_equal(faces, [[0, 1, 2], [0, 2, 3], [3, 2, 4],
                                          [1, 5, 6], [1, 6, 2], [1, 2, 4]])


def test_off_counts_on_the_first_line(tmp_path):
    path = tmp_path / "one.off"
    path.write_text("OFF 3 1 0\n0 0 0\n1 0 0\n0 1 0\n3  0 1 2\n")
    pts, faces = read_mesh(path)
    assert pts.shape == (3, 3)
    np.testing.assert_array_equal(faces, [[0, 1, 2]])


@pytest.mark.data
def test_real_off_file():
    path = DATA / "cat" / "cat-5.off"
    if not path.is_file():
        pytest.skip("../shared/data is absent")
    pts, faces = read_mesh(path)
    assert pts.shape == (7207, 3) and faces.shape[1] == 3 and faces.max() == 7206


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_mesh(tmp_path / "nope.obj")


@pytest.mark.parametrize("name, text", [
    ("bad.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n"),            # truncated
    ("bad.off", "COFF\n1 0 0\n0 0 0 1 1 1 1\n"),          # unsupported variant
    ("bad.xyz", "1 2 3\n"),                               # unknown format
    ("points.obj", "v 0 0 0\nv 1 0 0\n"),                 # no faces
    ("range.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n"),  # face beyond the vertices
])
def test_unreadable_files_are_morph_errors(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(MorphError, match=name):
        read_mesh(path)


def test_pc2_layout_and_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    frames = rng.normal(size=(5, 11, 3))
    path = tmp_path / "c.pc2"
    write_pc2(path, frames, start=1.0, sample_rate=1.0)
    raw = path.read_bytes()
    magic, version, n, start, rate, k = struct.unpack("<12siiffi", raw[:32])
    assert (magic, version, n, start, rate, k) == (b"POINTCACHE2\0", 1, 11, 1.0, 1.0, 5)
    assert len(raw) == 32 + 5 * 11 * 3 * 4
    np.testing.assert_array_equal(np.frombuffer(raw[32:], "<f4").reshape(5, 11, 3),
                                  frames.astype(np.float32))
    back = read_pc2(path)
    assert back.dtype == np.float32 and back.shape == (5, 11, 3)
    np.testing.assert_array_equal(back, frames.astype(np.float32))


def test_pc2_bad_files(tmp_path):
    path = tmp_path / "x.pc2"
    path.write_bytes(b"POINTCACHE3\0" + bytes(20))
    with pytest.raises(MorphError, match="signature"):
        read_pc2(path)
    write_pc2(path, np.zeros((2, 3, 3)))
    path.write_bytes(path.read_bytes()[:-4])
    with pytest.raises(MorphError, match="header says"):
        read_pc2(path)
    path.write_bytes(b"short")
    with pytest.raises(MorphError, match="short"):
        read_pc2(path)
    with pytest.raises(MorphError, match="shape"):
        write_pc2(path, np.zeros((3, 3)))


@pytest.mark.blender
def test_obj_exported_by_blender_keeps_vertex_order(tmp_path):
    """Blender's OBJ exporter writes per-corner normals and UVs and keeps the mesh's vertex
    order, so a .pc2 written for the file plays on the Blender mesh."""
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_monkey_add()
    me = bpy.context.active_object.data
    co = np.zeros(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    path = tmp_path / "suzanne.obj"
    bpy.ops.wm.obj_export(filepath=str(path), export_selected_objects=True,
                          export_materials=False, forward_axis="Y", up_axis="Z")
    assert "vn " in path.read_text() and "vt " in path.read_text()
    pts, faces = read_mesh(path)
    np.testing.assert_allclose(pts, co.reshape(-1, 3), atol=1e-6)   # 6 decimals in the file
    assert len(faces) == sum(len(p.vertices) - 2 for p in me.polygons)


@pytest.mark.blender
def test_pc2_plays_in_blenders_mesh_cache_modifier(tmp_path):
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_monkey_add()
    ob = bpy.context.active_object
    n = len(ob.data.vertices)
    co = np.zeros(n * 3)
    ob.data.vertices.foreach_get("co", co)
    frames = np.stack([co.reshape(-1, 3) * (1 + 0.1 * k) + [0.5 * k, 0, 0] for k in range(4)])
    write_pc2(tmp_path / "c.pc2", frames)
    mod = ob.modifiers.new("cache", "MESH_CACHE")
    mod.cache_format = "PC2"
    mod.filepath = str(tmp_path / "c.pc2")
    mod.frame_start = 1.0
    scene = bpy.context.scene
    for k in range(4):
        scene.frame_set(1 + k)                       # sample k at frame_start + k
        evaluated = ob.evaluated_get(bpy.context.evaluated_depsgraph_get())
        mesh = evaluated.to_mesh()
        got = np.zeros(n * 3)
        mesh.vertices.foreach_get("co", got)
        evaluated.to_mesh_clear()
        np.testing.assert_allclose(got.reshape(-1, 3), frames[k], atol=1e-6)
