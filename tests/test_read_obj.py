"""OBJ and PLY files as they come: valid oddities read right (tabs, comments, continued
lines, negative indices between vertex lines, binary PLY mixing triangles and quads), broken
lines refused with their line number, never a silently different mesh."""

import struct

import numpy as np
import pytest

from solver.errors import MeshError
from solver.io.read_mesh import read_mesh


def obj(tmp_path, text, name="m.obj"):
    p = tmp_path / name
    p.write_text(text)
    return p


def refused(path, *words):
    with pytest.raises(MeshError) as e:
        read_mesh(path)
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg
    for w in words:
        assert w in msg, (w, msg)
    return msg


SQUARE = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n"


def test_tabs_are_white_space(tmp_path):
    m = read_mesh(obj(tmp_path, SQUARE.replace(" ", "\t")))
    ref = read_mesh(obj(tmp_path, SQUARE, "ref.obj"))
    assert np.array_equal(m.V, ref.V) and np.array_equal(m.F, ref.F)
    m = read_mesh(obj(tmp_path, "v\t0 0 0\nv \t1\t0 0\nv\t\t1 1 0\nf\t1 2 3\n"))
    assert m.V.shape == (3, 3) and np.array_equal(m.F, [[0, 1, 2]])


def test_windows_and_old_mac_line_endings_and_form_feeds_read_the_same(tmp_path):
    ref = read_mesh(obj(tmp_path, SQUARE, "ref.obj"))
    for i, text in enumerate((SQUARE.replace("\n", "\r\n"), SQUARE.replace("\n", "\r"),
                              SQUARE.replace(" ", "\f").replace("\n", "\v\r\n"))):
        p = tmp_path / f"m{i}.obj"
        p.write_bytes(text.encode())
        m = read_mesh(p)
        assert np.array_equal(m.V, ref.V) and np.array_equal(m.F, ref.F)


def test_comments_continuations_and_leading_space(tmp_path):
    text = ("# a square\n  v 0 0 0 # first\nv 1 0 \\\n 0\nv 1 1 0\nv 0 1 0\n"
            "f 1 2 \\\n3 # the first half\n   f 1 3 4\n")
    m = read_mesh(obj(tmp_path, text))
    ref = read_mesh(obj(tmp_path, SQUARE, "ref.obj"))
    assert np.array_equal(m.V, ref.V) and np.array_equal(m.F, ref.F)
    # a broken line after a continued one is named by its line in the file
    refused(obj(tmp_path, "v 0 0 \\\n0\nv 1 0 0\nv 1 1\nf 1 2 3\n", "b.obj"), "line 4", "'v'", "has 2")


def test_consecutive_and_scattered_lines_read_the_same(tmp_path):
    # runs of consecutive v (f) lines are read as one slice, scattered ones line by line
    scattered = ("v 0 0 0\nvn 0 0 1\nv 1 0 0\ng a\nv 1 1 0\nv 0 1 0\nf 1 2 3\ns 1\n"
                 "f 1 3 4\n")
    m = read_mesh(obj(tmp_path, scattered))
    ref = read_mesh(obj(tmp_path, SQUARE, "ref.obj"))
    assert np.array_equal(m.V, ref.V) and np.array_equal(m.F, ref.F)
    assert np.array_equal(ref.V, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    assert np.array_equal(ref.F, [[0, 1, 2], [0, 2, 3]])
    refused(obj(tmp_path, SQUARE.replace("f 1 3 4", "f 1 3 v"), "b.obj"), "line 6", "'v'")


def test_a_vertex_line_with_two_coordinates_is_refused(tmp_path):
    # (read before as some other mesh: the numbers regrouped in threes)
    text = "v 0 0 0\nv 1 0 0\nv 1 1\nv 0 1 0\nv 2 2 2\nf 1 2 3\nf 1 3 4\n"
    refused(obj(tmp_path, text), "line 3", "three coordinates", "has 2")
    refused(obj(tmp_path, "v 0 0 0\nv 1 0 zero\nv 0 1 0\nf 1 2 3\n", "x.obj"), "line 2", "'zero'", "not a number")


def test_extra_vertex_fields_are_kept_out_of_the_positions(tmp_path):
    # v x y z w and v x y z r g b are both valid
    text = "v 0 0 0 1\nv 1 0 0 0.5 0.5 0.5\nv 1 1 0\nf 1 2 3\n"
    m = read_mesh(obj(tmp_path, text))
    assert np.array_equal(m.V, [[0, 0, 0], [1, 0, 0], [1, 1, 0]])


def test_a_face_line_without_vertices_is_refused(tmp_path):
    refused(obj(tmp_path, SQUARE + "f\n"), "line 7", "'f' line", "has 0")
    refused(obj(tmp_path, SQUARE + "f   \n", "b.obj"), "line 7", "has 0")
    refused(obj(tmp_path, SQUARE + "f 1 2 x\n", "c.obj"), "line 7", "'x'")
    refused(obj(tmp_path, SQUARE + "f 1/ 2/ 3/\n", "d.obj"), "line 7", "'1/'")


def test_negative_indices_count_back_from_the_line(tmp_path):
    # each face refers to the three vertices just before it (not the file's last three)
    text = ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf -3/-3 -2/-2 -1/-1\n"
            "v 5 0 0\nv 6 0 0\nv 5 1 0\nvt 0.5 0\nvt 1 0.5\nvt 0.5 1\nf -3/-3 -2/-2 -1/-1\n")
    m = read_mesh(obj(tmp_path, text))
    assert np.array_equal(m.F, [[0, 1, 2], [3, 4, 5]])
    assert np.allclose(m.uv[1], [[0.5, 0], [1, 0.5], [0.5, 1]])
    refused(obj(tmp_path, "v 0 0 0\nv 1 0 0\nf -1 -2 -3\nv 0 1 0\n", "b.obj"), "line 3", "-3",
            "2 'v' lines before it")


def test_mixed_corner_formats_and_polygons(tmp_path):
    text = ("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n"
            "f 1/1/1 2/2/1 3/3/1 4/4/1\nf 2//1 5//1 3//1\n")
    m = read_mesh(obj(tmp_path, text))
    assert np.array_equal(m.F, [[0, 1, 2], [0, 2, 3], [1, 4, 2]])
    assert m.uv is None  # not every corner names a texture coordinate
    assert np.array_equal(m.face_polygon, [0, 0, 1])


def _binary_ply(path, V, polygons, endian="<"):
    head = (f"ply\nformat binary_{'little' if endian == '<' else 'big'}_endian 1.0\ncomment mixed\n"
            f"element vertex {len(V)}\nproperty float x\nproperty float y\nproperty float z\n"
            f"element face {len(polygons)}\nproperty list uchar int vertex_indices\n"
            "property uchar flags\nend_header\n").encode()
    body = b"".join(struct.pack(endian + "3f", *p) for p in V)
    for poly in polygons:
        body += struct.pack(endian + "B", len(poly)) + struct.pack(f"{endian}{len(poly)}i", *poly)
        body += struct.pack(endian + "B", 7)
    path.write_bytes(head + body)
    return path


@pytest.mark.parametrize("endian", ["<", ">"])
def test_binary_ply_mixing_triangles_and_quads(tmp_path, endian):
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]], float)
    p = _binary_ply(tmp_path / "m.ply", V, [[0, 1, 2, 3], [1, 4, 2], [4, 5, 2]], endian)
    m = read_mesh(p)
    assert np.array_equal(m.V, V)
    assert np.array_equal(m.F, [[0, 1, 2], [0, 2, 3], [1, 4, 2], [4, 5, 2]])
    assert np.array_equal(m.face_polygon, [0, 0, 1, 2])
    short = tmp_path / "short.ply"
    short.write_bytes(p.read_bytes()[:-5])
    refused(short, "ends inside")
