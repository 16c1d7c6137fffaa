"""Procedural meshes: counts, unit normals, outward CCW winding, closedness, validation of user data."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from grader.core.errors import InputError
from grader.engine import meshes
from grader.engine.meshes import Mesh, cube, faceted, from_arrays, pawn, plane, sphere, torus

SMOOTH = {
    "sphere(2,3)": lambda: sphere(2, 3),
    "sphere(3,4)": lambda: sphere(3, 4),
    "sphere(16,32)": lambda: sphere(16, 32, radius=2.5),
    "pawn(3)": lambda: pawn(3),
    "pawn(8)": lambda: pawn(8),
    "pawn(32)": lambda: pawn(32),
    "pawn(96)": lambda: pawn(96),
    "torus(3)": lambda: torus(tessellation=3),
    "torus()": lambda: torus(),
    "torus(2,0.5,48)": lambda: torus(2.0, 0.5, 48),
}
FLAT = {
    "plane()": lambda: plane(),
    "plane(3,5)": lambda: plane(3.0, 5),
    "cube()": lambda: cube(),
    "cube(3,1)": lambda: cube(3, 1.0),
    "faceted(sphere)": lambda: faceted(sphere(6, 8)),
    "faceted(pawn)": lambda: faceted(pawn(12)),
    "faceted(torus)": lambda: faceted(torus(tessellation=8)),
}
ALL = {**SMOOTH, **FLAT}
CLOSED = [k for k in ALL if not k.startswith("plane")]


@pytest.fixture(params=list(ALL), scope="module")
def mesh_case(request) -> tuple[str, Mesh]:
    return request.param, ALL[request.param]()


def _cross(mesh: Mesh) -> np.ndarray:
    """Unnormalised geometric normals cross(b - a, c - a), float64, (T, 3)."""
    p = mesh.positions.astype(np.float64)[mesh.indices.astype(np.int64)]
    return np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])


def _relative_area(mesh: Mesh) -> np.ndarray:
    """|cross| / (|b - a| |c - a|): the sine of the corner angle at a, 0 for zero-area triangles."""
    p = mesh.positions.astype(np.float64)[mesh.indices.astype(np.int64)]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    scale = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
    return np.linalg.norm(np.cross(e1, e2), axis=1) / np.where(scale > 0, scale, 1.0)


def _directed_edges(mesh: Mesh) -> Counter:
    """Directed edges keyed by quantised positions (so duplicated vertices count as the same)."""
    key = [tuple(q) for q in np.rint(mesh.positions.astype(np.float64) * 1e4).astype(np.int64)]
    tri = mesh.indices.astype(np.int64)
    edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    return Counter((key[a], key[b]) for a, b in edges)


def _signed_volume(mesh: Mesh) -> float:
    p = mesh.positions.astype(np.float64)[mesh.indices.astype(np.int64)]
    return float(np.einsum("ij,ij->", p[:, 0], np.cross(p[:, 1], p[:, 2])) / 6.0)


# --------------------------------------------------------------------------------------------------
# properties every built-in mesh has


def test_dtypes_shapes_and_read_only(mesh_case):
    _, mesh = mesh_case
    assert mesh.positions.dtype == np.float32 and mesh.positions.shape == (mesh.vertex_count, 3)
    assert mesh.normals.dtype == np.float32 and mesh.normals.shape == (mesh.vertex_count, 3)
    assert mesh.indices.dtype == np.uint32 and mesh.indices.shape == (mesh.triangle_count, 3)
    assert mesh.triangle_count >= 1 and int(mesh.indices.max()) < mesh.vertex_count
    for array in (mesh.positions, mesh.normals, mesh.indices):
        assert array.flags.c_contiguous and not array.flags.writeable
    assert np.isfinite(mesh.positions).all() and np.isfinite(mesh.normals).all()


def test_normals_unit_length(mesh_case):
    _, mesh = mesh_case
    np.testing.assert_allclose(np.linalg.norm(mesh.normals.astype(np.float64), axis=1), 1.0, atol=1e-5)


def test_no_zero_area_triangles(mesh_case):
    _, mesh = mesh_case
    assert _relative_area(mesh).min() > 1e-3


def test_ccw_seen_from_outside_agrees_with_vertex_normals(mesh_case):
    _, mesh = mesh_case
    cross = _cross(mesh)
    mean_normal = mesh.normals.astype(np.float64)[mesh.indices.astype(np.int64)].mean(axis=1)
    assert (np.einsum("ij,ij->i", cross, mean_normal) > 0).all()
    # and with the face normal faceted() assigns
    face = faceted(mesh).normals.astype(np.float64)[::3]
    assert (np.einsum("ij,ij->i", cross, face) > 0).all()


@pytest.mark.parametrize("name", CLOSED)
def test_closed_and_consistently_oriented(name):
    """Every edge is used once in each direction: closed (two triangles per edge), no flipped faces."""
    edges = _directed_edges(ALL[name]())
    assert set(edges.values()) == {1}
    assert all((b, a) in edges for a, b in edges)


@pytest.mark.parametrize("name", CLOSED)
def test_outward_winding_encloses_positive_volume(name):
    assert _signed_volume(ALL[name]()) > 0


# --------------------------------------------------------------------------------------------------
# sphere


@pytest.mark.parametrize(("stacks", "slices"), [(2, 3), (3, 4), (5, 7), (16, 32)])
def test_sphere_counts(stacks, slices):
    mesh = sphere(stacks, slices)
    assert mesh.vertex_count == 2 + (stacks - 1) * (slices + 1)  # the seam column is duplicated
    assert mesh.triangle_count == 2 * slices * (stacks - 1)


def test_sphere_positions_at_radius_and_normals_radial():
    mesh = sphere(12, 20, radius=2.5)
    p = mesh.positions.astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 2.5, rtol=1e-6)
    np.testing.assert_allclose(mesh.normals, p / 2.5, atol=1e-6)
    assert p[:, 1].max() == pytest.approx(2.5) and p[:, 1].min() == pytest.approx(-2.5)


def test_sphere_volume_converges():
    assert _signed_volume(sphere(64, 128)) == pytest.approx(4.0 / 3.0 * np.pi, rel=2e-3)


# --------------------------------------------------------------------------------------------------
# pawn


@pytest.mark.parametrize("tessellation", [3, 8, 32, 64])
def test_pawn_dimensions(tessellation):
    mesh = pawn(tessellation)
    y = mesh.positions[:, 1]
    assert y.min() == pytest.approx(-1.0, abs=1e-6) and y.max() == pytest.approx(1.0, abs=1e-6)
    radius = np.hypot(mesh.positions[:, 0], mesh.positions[:, 2])
    assert 0.55 <= radius.max() <= 0.65
    assert mesh.vertex_count > tessellation * 12  # the profile has at least 12 points


def test_pawn_flat_cap():
    mesh = pawn(16)
    down = np.all(mesh.normals == np.float32([0, -1, 0]), axis=1)
    assert np.all(mesh.positions[down, 1] == np.float32(-1.0))
    assert down.sum() == 17 + 1  # a duplicated rim ring (with its seam vertex) plus the centre
    rim = np.isclose(mesh.positions[:, 1], -1.0) & ~down
    assert rim.sum() == 17  # the side's own copy of the rim, with side normals
    assert np.abs(mesh.normals[rim, 1]).max() < 0.5


def test_pawn_top_is_a_single_pole():
    mesh = pawn(16)
    top = mesh.positions[:, 1] == mesh.positions[:, 1].max()
    assert top.sum() == 1
    np.testing.assert_array_equal(mesh.positions[top][0], [0, 1, 0])
    np.testing.assert_array_equal(mesh.normals[top][0], [0, 1, 0])


FINE = {"pawn": lambda: pawn(192), "torus": lambda: torus(tessellation=128),
        "sphere": lambda: sphere(64, 128)}


@pytest.mark.parametrize("build", FINE.values(), ids=FINE.keys())
def test_smooth_normals_match_the_surface(build):
    """Analytic normals agree with area-weighted face normals of the fine mesh (flat cap excluded)."""
    mesh = build()
    # seam vertices are bit-identical copies (for texture coordinates): weld them first
    _, welded = np.unique(np.concatenate([mesh.positions, mesh.normals], axis=1), axis=0, return_inverse=True)
    welded = welded.ravel()
    tri = welded[mesh.indices.astype(np.int64)]
    accumulated = np.zeros((welded.max() + 1, 3))
    np.add.at(accumulated, tri.ravel(), np.repeat(_cross(mesh), 3, axis=0))
    estimate = (accumulated / np.linalg.norm(accumulated, axis=1, keepdims=True))[welded]
    side = mesh.normals[:, 1] != -1.0
    cos = np.einsum("ij,ij->i", estimate[side], mesh.normals[side])
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 2.0


# --------------------------------------------------------------------------------------------------
# plane, cube, torus


def test_plane():
    mesh = plane(3.0, 4)
    assert (mesh.vertex_count, mesh.triangle_count) == (25, 32)
    assert np.all(mesh.positions[:, 1] == 0) and np.all(mesh.normals == np.float32([0, 1, 0]))
    np.testing.assert_allclose([mesh.positions[:, 0].min(), mesh.positions[:, 0].max()], [-1.5, 1.5])
    np.testing.assert_allclose([mesh.positions[:, 2].min(), mesh.positions[:, 2].max()], [-1.5, 1.5])
    cross = _cross(mesh)
    assert np.all(cross[:, 1] > 0) and np.allclose(cross[:, [0, 2]], 0)
    assert np.abs(cross[:, 1]).sum() / 2 == pytest.approx(9.0)  # covers the square once


@pytest.mark.parametrize("n", [1, 2, 5])
def test_cube(n):
    mesh = cube(n, size=3.0)
    assert (mesh.vertex_count, mesh.triangle_count) == (6 * (n + 1) ** 2, 12 * n * n)
    assert np.abs(mesh.positions).max() == pytest.approx(1.5)
    axes = {tuple(v) for v in mesh.normals.tolist()}
    assert axes == {tuple(v) for v in np.vstack([np.eye(3), -np.eye(3)]).tolist()}
    # every vertex lies on the face its normal names
    np.testing.assert_allclose(np.einsum("ij,ij->i", mesh.positions, mesh.normals), 1.5, atol=1e-6)
    # faceted by nature: each triangle's vertex normals are its face normal
    face = _cross(mesh) / np.linalg.norm(_cross(mesh), axis=1, keepdims=True)
    np.testing.assert_allclose(mesh.normals[mesh.indices], np.repeat(face[:, None], 3, axis=1), atol=1e-6)
    assert _signed_volume(mesh) == pytest.approx(27.0, rel=1e-6)


@pytest.mark.parametrize("tessellation", [3, 4, 7, 32])
def test_torus_counts_and_geometry(tessellation):
    mesh = torus(2.0, 0.5, tessellation)
    tube = max(3, tessellation // 2)
    assert (mesh.vertex_count, mesh.triangle_count) == ((tessellation + 1) * (tube + 1), 2 * tessellation * tube)
    p = mesh.positions.astype(np.float64)
    ring = np.hypot(p[:, 0], p[:, 2])
    # distance to the major circle is the minor radius, and the normal points away from it
    centre = np.stack([p[:, 0] * 2.0 / ring, np.zeros_like(ring), p[:, 2] * 2.0 / ring], -1)
    np.testing.assert_allclose(np.linalg.norm(p - centre, axis=1), 0.5, rtol=1e-5)
    np.testing.assert_allclose(mesh.normals, (p - centre) / 0.5, atol=1e-5)


# --------------------------------------------------------------------------------------------------
# faceted


def test_faceted_layout():
    source = sphere(4, 6)
    mesh = faceted(source)
    assert (mesh.vertex_count, mesh.triangle_count) == (3 * source.triangle_count, source.triangle_count)
    np.testing.assert_array_equal(mesh.indices.ravel(), np.arange(mesh.vertex_count))
    np.testing.assert_array_equal(mesh.positions, source.positions[source.indices.ravel()])
    np.testing.assert_array_equal(mesh.normals[0::3], mesh.normals[1::3])
    np.testing.assert_array_equal(mesh.normals[0::3], mesh.normals[2::3])


def test_faceted_zero_area_triangle_gets_zero_normal_not_nan():
    positions = [[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0], [0.1, 0.2, 0.3], [0.3, 0.6, 0.9]]
    user = from_arrays(positions, np.zeros((6, 3)), [[0, 1, 2], [0, 1, 3], [3, 3, 3], [0, 4, 5]])
    mesh = faceted(user)
    assert np.isfinite(mesh.normals).all()
    np.testing.assert_array_equal(mesh.normals[0:3], 0)   # collinear
    np.testing.assert_array_equal(mesh.normals[3:6], [[0, 0, 1]] * 3)
    np.testing.assert_array_equal(mesh.normals[6:9], 0)   # one repeated vertex
    np.testing.assert_array_equal(mesh.normals[9:12], 0)  # collinear after float32 rounding


# --------------------------------------------------------------------------------------------------
# from_arrays


def _valid():
    return [[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 1]] * 3, [[0, 1, 2]]


def test_from_arrays_keeps_user_data_as_given():
    positions = [[0, 0, 0], [1, 0, 0], [1, 0, 0], [0, 1, 0]]
    normals = [[0, 0, 0], [0, 0, 5], [0, 0, 1], [1e-20, 0, 0]]  # zero, long and tiny normals are legal
    indices = np.array([[0, 1, 2], [0, 1, 3]], dtype=np.int64)  # the first one has zero area
    mesh = from_arrays(positions, normals, indices)
    np.testing.assert_array_equal(mesh.normals, np.float32(normals))
    np.testing.assert_array_equal(mesh.positions, np.float32(positions))
    np.testing.assert_array_equal(mesh.indices, indices)
    assert mesh.indices.dtype == np.uint32 and mesh.positions.dtype == np.float32


def test_from_arrays_copies():
    positions = np.array(_valid()[0], dtype=np.float32)
    mesh = from_arrays(positions, *_valid()[1:])
    positions[0, 0] = 7
    assert mesh.positions[0, 0] == 0 and positions.flags.writeable


def _bad(field_index, value):
    args = list(_valid())
    args[field_index] = value
    return args


@pytest.mark.parametrize(("args", "field"), [
    (_bad(0, [[0, 0], [1, 0], [0, 1]]), "positions"),
    (_bad(0, [[0, 0, 0], [1, 0], [0, 1, 0]]), "positions"),      # ragged
    (_bad(0, [["a", 0, 0]] * 3), "positions"),
    (_bad(0, np.zeros((0, 3))), "positions"),
    (_bad(0, [[0, 0, 0], [1, np.nan, 0], [0, 1, 0]]), "positions[1]"),
    (_bad(0, [[0, 0, 0], [1, 0, 0], [0, 1, 1e300]]), "positions[2]"),  # overflows float32
    (_bad(1, [[0, 0, 1]] * 2), "normals"),
    (_bad(1, [[0, 0, 1], [0, 0, 1], [np.inf, 0, 1]]), "normals[2]"),
    (_bad(2, [0, 1, 2]), "indices"),
    (_bad(2, np.zeros((0, 3), dtype=int)), "indices"),
    (_bad(2, [[0.0, 1.0, 2.0]]), "indices"),
    (_bad(2, [[0, 1, 2], [0, 1, 2], [0, 1, 2], [0, 2, 1], [0, 1, 3]]), "indices[4]"),
    (_bad(2, [[0, 1, 2], [-1, 1, 2]]), "indices[1]"),
])
def test_from_arrays_errors_name_the_field(args, field):
    with pytest.raises(InputError) as info:
        from_arrays(*args, name="student.obj")
    assert info.value.field == field
    assert info.value.file == "student.obj"
    assert str(info.value).startswith(f"student.obj: {field}: ")


# --------------------------------------------------------------------------------------------------
# argument validation


@pytest.mark.parametrize("call", [
    lambda: sphere(1, 8), lambda: sphere(4, 2), lambda: sphere(4, 8, radius=0), lambda: sphere(4, 8, -1.0),
    lambda: sphere(4.5, 8), lambda: sphere(True, 8), lambda: sphere(4, 8, float("nan")),
    lambda: pawn(2), lambda: pawn(16.0),
    lambda: plane(0), lambda: plane(2.0, 0), lambda: cube(0), lambda: cube(1, -2.0),
    lambda: torus(tessellation=2), lambda: torus(0.0, 0.1), lambda: torus(1.0, 0.0), lambda: torus(1.0, 1.0),
])
def test_bad_arguments_raise_value_error(call):
    with pytest.raises(ValueError):
        call()


def test_numpy_integers_are_accepted():
    assert sphere(np.int64(3), np.int32(4)).vertex_count == 12


def test_public_names():
    assert set(meshes.__all__) == {"Mesh", "sphere", "pawn", "plane", "cube", "torus", "faceted",
                                   "from_arrays"}


# --------------------------------------------------------------------------------------------------
# texture coordinates


@pytest.mark.parametrize("build", [lambda: sphere(8, 12), lambda: pawn(12), lambda: torus(tessellation=12),
                                   lambda: plane(2.0, 3), lambda: cube(2), lambda: faceted(sphere(4, 6))],
                         ids=["sphere", "pawn", "torus", "plane", "cube", "faceted"])
def test_every_builtin_mesh_has_texture_coordinates_in_the_unit_square(build):
    mesh = build()
    assert mesh.texcoords.dtype == np.float32 and mesh.texcoords.shape == (mesh.vertex_count, 2)
    assert mesh.texcoords.min() >= 0.0 and mesh.texcoords.max() <= 1.0
    # no triangle spans the seam: within a triangle u and v change by at most half the square (pole fans,
    # whose pole vertex has u = 0.5, left out)
    on_axis = np.all(mesh.positions[:, [0, 2]] == 0, axis=1)
    keep = ~on_axis[mesh.indices].any(axis=1)
    t = mesh.texcoords[mesh.indices[keep]]
    assert keep.sum() > 0.5 * len(keep) and (t.max(axis=1) - t.min(axis=1)).max() <= 0.5


def test_sphere_texture_coordinates_follow_longitude_and_latitude():
    mesh = sphere(8, 16)
    p, t = mesh.positions.astype(np.float64), mesh.texcoords.astype(np.float64)
    side = np.abs(p[:, 1]) < 0.999
    np.testing.assert_allclose(t[:, 1], np.arccos(np.clip(p[:, 1], -1, 1)) * -1 / np.pi + 1, atol=1e-6)
    phi = np.mod(np.arctan2(-p[side, 2], p[side, 0]), 2 * np.pi) / (2 * np.pi)
    u = t[side, 0]
    np.testing.assert_allclose(np.where(np.isclose(u, 1.0) & np.isclose(phi, 0.0), 1.0, phi), u, atol=1e-6)
    # the seam column copies column 0 bit for bit
    assert (u == 1.0).sum() == (u == 0.0).sum() == 7
    np.testing.assert_array_equal(mesh.positions[side][u == 1.0], mesh.positions[side][u == 0.0])


def test_plane_texture_coordinates_and_inline_meshes():
    mesh = plane(2.0, 1)
    by_corner = {(p[0], p[2]): tuple(t) for p, t in zip(mesh.positions.tolist(), mesh.texcoords.tolist(), strict=True)}
    assert by_corner[(-1.0, 1.0)] == (0.0, 0.0) and by_corner[(1.0, -1.0)] == (1.0, 1.0)
    tri = from_arrays([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 1]] * 3, [[0, 1, 2]])
    assert np.all(tri.texcoords == 0)
    tri = from_arrays([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 1]] * 3, [[0, 1, 2]], [[0, 0], [1, 0], [0, 1]])
    assert tri.texcoords[1].tolist() == [1.0, 0.0]
    with pytest.raises(InputError, match=r"expected shape \(N, 2\)"):
        from_arrays([[0, 0, 0]] * 3, [[0, 0, 1]] * 3, [[0, 1, 2]], [[0, 0, 0]] * 3)
    with pytest.raises(InputError, match="2 texcoords for 3 positions"):
        from_arrays([[0, 0, 0]] * 3, [[0, 0, 1]] * 3, [[0, 1, 2]], [[0, 0]] * 2)
