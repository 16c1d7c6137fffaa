"""Procedural triangle meshes (pure numpy) and validation of user-supplied ones.

Conventions, shared by every mesh here:

* object space, right-handed, +y up; lengths in object-space units (the scene's model matrix places them);
* ``positions`` (V, 3) float32, ``normals`` (V, 3) float32 unit vectors in object space,
  ``indices`` (T, 3) uint32, ``texcoords`` (V, 2) float32 texture coordinates (u, v) in [0, 1];
* front faces are counter-clockwise seen from outside, i.e. ``cross(b - a, c - a)`` points outward,
  the same side as the vertex normals;
* the built-in meshes contain no zero-area triangles (poles are triangle fans, not collapsed quads).

Surfaces of revolution (sphere, torus, pawn) revolve a profile curve given in the (r, y) half-plane
around the +y axis: profile point (r, y) at angle phi goes to (r cos phi, y, -r sin phi), which is a
counter-clockwise rotation seen from +y.

Texture coordinates: surfaces of revolution have u = phi / 2 pi around the axis and v running from 1 at the
first profile point (the top) to 0 at the last by arc length (the torus: around the tube, from its top
outward); their seam (phi = 0 = 2 pi, and the torus's tube seam) has duplicated vertices, positions and normals
bit-identical to the ones they copy, so the surface is unchanged. A pole is one vertex with u = 0.5. The plane
has u along +x and v along -z (v = 1 at the far edge, seen from +y); every cube face maps the whole [0, 1]^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from numbers import Integral, Real

import numpy as np

from grader.core.errors import InputError

__all__ = ["Mesh", "sphere", "pawn", "plane", "cube", "torus", "faceted", "from_arrays"]


@dataclass(frozen=True, eq=False)
class Mesh:
    """An indexed triangle mesh in object space. The arrays are read-only copies.

    ``eq=False``: comparing numpy arrays with ``==`` is element-wise, so meshes compare by identity.
    """

    positions: np.ndarray  # (V, 3) float32, object space
    normals: np.ndarray    # (V, 3) float32, object space, unit length (user meshes may hold zero vectors)
    indices: np.ndarray    # (T, 3) uint32, counter-clockwise seen from outside
    texcoords: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (V, 2) float32 (u, v); default 0

    def __post_init__(self) -> None:
        if self.texcoords is None or len(self.texcoords) == 0:
            object.__setattr__(self, "texcoords", np.zeros((len(self.positions), 2)))
        for name, dtype in (("positions", np.float32), ("normals", np.float32), ("indices", np.uint32),
                            ("texcoords", np.float32)):
            array = np.array(getattr(self, name), dtype=dtype, order="C", copy=True)
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @property
    def vertex_count(self) -> int:
        return int(self.positions.shape[0])

    @property
    def triangle_count(self) -> int:
        return int(self.indices.shape[0])


# --------------------------------------------------------------------------------------------------
# argument checks


def _check_int(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def _check_positive(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


# --------------------------------------------------------------------------------------------------
# helpers


def _merge(*meshes: Mesh) -> Mesh:
    """Concatenate meshes into one (indices are offset; shared-looking vertices stay separate)."""
    offsets = np.cumsum([0] + [m.vertex_count for m in meshes[:-1]])
    return Mesh(
        np.concatenate([m.positions for m in meshes]),
        np.concatenate([m.normals for m in meshes]),
        np.concatenate([m.indices.astype(np.int64) + o for m, o in zip(meshes, offsets, strict=True)]),
        np.concatenate([m.texcoords for m in meshes]),
    )


def _revolve(r, y, nr, ny, slices: int, *, poles: tuple[bool, bool] = (False, False),
             wrap: bool = False) -> Mesh:
    """Revolve a profile around +y.

    The profile points ``(r[i], y[i])`` (object-space units) are ordered so that the outward normal
    ``(nr[i], ny[i])`` is the profile tangent rotated by +90 degrees (e.g. top to bottom down the
    outside of a solid). ``poles[0]`` / ``poles[1]``: the first / last point lies on the axis and
    becomes a single vertex closed with a triangle fan. ``wrap``: the profile is a closed loop.
    Texture coordinates as the module docstring says (seam columns and, with ``wrap``, the closing ring
    duplicated).
    """
    r, y, nr, ny = (np.asarray(a, dtype=np.float64) for a in (r, y, nr, ny))
    top, bottom = poles
    # v by arc length along the profile: 1 at the first point, 0 at the last (or, wrapped, back at the first)
    pts = np.stack([r, y], -1)
    if wrap:
        pts = np.concatenate([pts, pts[:1]])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    v_all = 1.0 - arc / arc[-1]
    ring = slice(1 if top else 0, len(r) - 1 if bottom else len(r))
    rr, yr, nrr, nyr, vr = r[ring], y[ring], nr[ring], ny[ring], v_all[:len(r)][ring]
    if wrap:  # the closing ring: a copy of the first, at v = 0
        rr, yr, nrr, nyr = (np.append(a, a[0]) for a in (rr, yr, nrr, nyr))
        vr = np.append(vr, 0.0)
    rings = len(rr)
    columns = slices + 1  # the seam column (phi = 2 pi) copies column 0 bit for bit

    phi = 2.0 * np.pi * np.arange(slices) / slices
    cos, sin = np.append(np.cos(phi), 1.0), np.append(np.sin(phi), 0.0)

    def revolve(a_r, a_y):  # (rings,) x (columns,) -> (rings * columns, 3)
        return np.stack(np.broadcast_arrays(a_r[:, None] * cos, a_y[:, None], -a_r[:, None] * sin),
                        axis=-1).reshape(-1, 3)

    positions = [revolve(rr, yr)]
    normals = revolve(nrr, nyr)
    normals = [normals / np.linalg.norm(normals, axis=1, keepdims=True)]
    u = np.arange(columns) / slices
    texcoords = [np.stack(np.broadcast_arrays(u[None, :], vr[:, None]), -1).reshape(-1, 2)]

    # quad (k, j) spans rings k, k+1 and columns j, j+1: triangles (a, b, c) and (a, c, d)
    j = np.arange(slices)
    j1 = j + 1
    k = np.arange(rings - 1)[:, None]
    a, b, c, d = k * columns + j, (k + 1) * columns + j, (k + 1) * columns + j1, k * columns + j1
    triangles = [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]

    next_vertex = rings * columns
    if top:
        positions.append([[0.0, y[0], 0.0]])
        normals.append([[0.0, math.copysign(1.0, ny[0]), 0.0]])
        texcoords.append(np.array([[0.5, v_all[0]]]))
        triangles.append(np.stack([np.full(slices, next_vertex), j, j1], -1))
        next_vertex += 1
    if bottom:
        last = (rings - 1) * columns
        positions.append([[0.0, y[-1], 0.0]])
        normals.append([[0.0, math.copysign(1.0, ny[-1]), 0.0]])
        texcoords.append(np.array([[0.5, v_all[len(r) - 1]]]))
        triangles.append(np.stack([last + j, np.full(slices, next_vertex), last + j1], -1))
    return Mesh(np.concatenate(positions), np.concatenate(normals), np.concatenate(triangles),
                np.concatenate(texcoords))


def _grid(size: float, subdivisions: int) -> Mesh:
    """The plane: size x size square in xz at y=0, normal +y, (subdivisions + 1)^2 vertices."""
    t = np.linspace(-size / 2.0, size / 2.0, subdivisions + 1)
    x, z = np.meshgrid(t, t, indexing="ij")  # vertex (i, j) = (t[i], 0, t[j]) -> index i * (n + 1) + j
    positions = np.stack([x, np.zeros_like(x), z], -1).reshape(-1, 3)
    normals = np.broadcast_to([0.0, 1.0, 0.0], positions.shape)
    n1 = subdivisions + 1
    i, j = np.meshgrid(np.arange(subdivisions), np.arange(subdivisions), indexing="ij")
    a = (i * n1 + j).ravel()
    b, c, d = a + 1, a + n1 + 1, a + n1  # a -> b is +z, a -> d is +x: cross(+z, +x) = +y
    indices = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)])
    texcoords = np.stack([x / size + 0.5, 0.5 - z / size], -1).reshape(-1, 2)  # u along +x, v along -z
    return Mesh(positions, normals, indices, texcoords)


def _face_normals(positions: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Unit geometric normals (T, 3) float64 of triangles; (0, 0, 0) for zero-area ones.

    A triangle counts as zero-area when the sine of its angle at the first vertex is below float32
    resolution (so collinear float32 data, after rounding, still gets a zero normal, never NaN).
    """
    p = np.asarray(positions, dtype=np.float64)[np.asarray(indices, dtype=np.int64)]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    n = np.cross(e1, e2)
    length = np.linalg.norm(n, axis=1)
    scale = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
    ok = length > np.finfo(np.float32).eps * scale
    out = np.zeros_like(n)
    out[ok] = n[ok] / length[ok, None]
    return out


# --------------------------------------------------------------------------------------------------
# pawn profile: a C1 cubic Hermite spline through control points (r, y), chord-length parametrised


# Top (on the axis) to the bottom rim; y spans [-1, 1], widest at the foot (r = 0.6).
_PAWN_PROFILE = np.array([
    (0.00, 1.00),   # top of the head (pole)
    (0.15, 0.97),
    (0.26, 0.89),
    (0.31, 0.77),   # head, widest
    (0.30, 0.65),
    (0.25, 0.55),
    (0.19, 0.48),
    (0.155, 0.435),
    (0.15, 0.405),  # neck
    (0.17, 0.38),
    (0.23, 0.365),
    (0.31, 0.355),  # collar, top
    (0.36, 0.32),   # collar edge
    (0.33, 0.28),
    (0.23, 0.265),
    (0.18, 0.235),  # under the collar
    (0.16, 0.14),
    (0.17, -0.05),  # body
    (0.21, -0.28),
    (0.29, -0.50),
    (0.41, -0.65),
    (0.53, -0.72),  # foot, upper shoulder
    (0.59, -0.79),
    (0.60, -0.87),  # foot rim
    (0.60, -1.00),  # bottom rim (cap edge)
])


def _pawn_curve(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Point (N, 2) and tangent d(r, y)/du (N, 2) of the pawn profile at parameters ``u`` in [0, 1]."""
    p = _PAWN_PROFILE
    # phantom end points: the pole's mirror image across the axis (a horizontal tangent there, so the
    # head is smooth at the pole); straight on past the rim
    p = np.concatenate([[[-p[1, 0], p[1, 1]]], p, [2 * p[-1] - p[-2]]])
    knots = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    knots = (knots - knots[1]) / (knots[-2] - knots[1])  # chord length; 0 at the pole, 1 at the rim
    tangents = (p[2:] - p[:-2]) / (knots[2:] - knots[:-2])[:, None]  # Catmull-Rom, at the real points
    p, knots = p[1:-1], knots[1:-1]
    seg = np.clip(np.searchsorted(knots, u, side="right") - 1, 0, len(p) - 2)
    h = (knots[seg + 1] - knots[seg])[:, None]
    s = (u - knots[seg])[:, None] / h
    p0, p1, m0, m1 = p[seg], p[seg + 1], tangents[seg] * h, tangents[seg + 1] * h
    point = ((2 * s**3 - 3 * s**2 + 1) * p0 + (s**3 - 2 * s**2 + s) * m0
             + (-2 * s**3 + 3 * s**2) * p1 + (s**3 - s**2) * m1)
    tangent = ((6 * s**2 - 6 * s) * (p0 - p1) + (3 * s**2 - 4 * s + 1) * m0
               + (3 * s**2 - 2 * s) * m1) / h
    return point, tangent


def _pawn_profile(samples: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``samples`` points along the pawn profile, top (pole) to bottom rim.

    Spacing is half by arc length, half by turning angle, so the tight collar and neck get points
    even at low counts. Returns r, y (object-space units) and the unit outward normal (nr, ny): the
    analytic tangent rotated by +90 degrees.
    """
    u = np.linspace(0.0, 1.0, 2049)
    point, tangent = _pawn_curve(u)
    length = np.linalg.norm(np.diff(point, axis=0), axis=1)
    turning = np.abs(np.diff(np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))))
    weight = np.concatenate([[0.0], np.cumsum(length / length.sum() + turning / turning.sum())])
    point, tangent = _pawn_curve(np.interp(np.linspace(0.0, 2.0, samples), weight, u))
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], -1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    point[0, 0] = 0.0  # exactly on the axis
    return point[:, 0], point[:, 1], normal[:, 0], normal[:, 1]


# --------------------------------------------------------------------------------------------------
# public builders


def sphere(stacks: int, slices: int, radius: float = 1.0) -> Mesh:
    """UV sphere centred at the origin, poles on the y axis.

    ``stacks`` bands from pole to pole (>= 2), ``slices`` segments around y (>= 3), ``radius`` in
    object-space units. One vertex per pole, closed with triangle fans:
    ``2 + (stacks - 1) * slices`` vertices, ``2 * slices * (stacks - 1)`` triangles.
    """
    stacks = _check_int("stacks", stacks, 2)
    slices = _check_int("slices", slices, 3)
    radius = _check_positive("radius", radius)
    theta = np.pi * np.arange(stacks + 1) / stacks  # polar angle from +y
    nr, ny = np.sin(theta), np.cos(theta)
    return _revolve(radius * nr, radius * ny, nr, ny, slices, poles=(True, True))


def pawn(tessellation: int) -> Mesh:
    """Chess pawn: round head, neck, collar, flared body and foot; a surface of revolution around +y.

    Height 2 (y in [-1, 1]), widest radius about 0.6 (at the foot), object-space units. ``tessellation``
    (>= 3) slices around the axis; the profile is sampled at ``max(tessellation, 12)`` points.
    Smooth normals come from the profile's derivative; the top is a pole (triangle fan); the bottom
    is a flat cap with its own -y normals (its rim vertices are duplicates of the side's).
    """
    slices = _check_int("tessellation", tessellation, 3)
    r, y, nr, ny = _pawn_profile(max(slices, 12))
    side = _revolve(r, y, nr, ny, slices, poles=(True, False))
    cap = _revolve([r[-1], 0.0], [y[-1], y[-1]], [0.0, 0.0], [-1.0, -1.0], slices, poles=(False, True))
    return _merge(side, cap)


def plane(size: float = 2.0, subdivisions: int = 1) -> Mesh:
    """Square ``size`` x ``size`` (object-space units) in the xz plane at y = 0, centred, normal +y.

    ``subdivisions`` x ``subdivisions`` quads, 2 triangles each; front face seen from +y.
    """
    return _grid(_check_positive("size", size), _check_int("subdivisions", subdivisions, 1))


def cube(subdivisions: int = 1, size: float = 2.0) -> Mesh:
    """Axis-aligned cube of edge ``size`` (object-space units) centred at the origin.

    Each face is a ``subdivisions`` x ``subdivisions`` grid with its own vertices carrying the face
    normal, so the cube is faceted: ``6 (n + 1)^2`` vertices, ``12 n^2`` triangles.
    """
    subdivisions = _check_int("subdivisions", subdivisions, 1)
    size = _check_positive("size", size)
    face = _grid(size, subdivisions)
    faces = []
    for axis in np.vstack([np.eye(3), -np.eye(3)]):
        # proper rotation taking +y to `axis` (x -> roll(axis), z -> x cross y): winding is kept
        x = np.roll(axis, 1)
        rotation = np.column_stack([x, axis, np.cross(x, axis)])
        faces.append(Mesh(face.positions @ rotation.T + axis * (size / 2.0),
                          face.normals @ rotation.T, face.indices, face.texcoords))
    return _merge(*faces)


def torus(major_radius: float = 1.0, minor_radius: float = 0.35, tessellation: int = 32) -> Mesh:
    """Ring torus in the xz plane around +y, centred at the origin (object-space units).

    ``tessellation`` (>= 3) segments around the major circle, ``max(3, tessellation // 2)`` around the
    tube; requires ``0 < minor_radius < major_radius`` (a self-intersecting torus has no outside).
    """
    major = _check_positive("major_radius", major_radius)
    minor = _check_positive("minor_radius", minor_radius)
    if minor >= major:
        raise ValueError(f"minor_radius must be < major_radius, got {minor} >= {major}")
    slices = _check_int("tessellation", tessellation, 3)
    tube = max(3, slices // 2)
    psi = 2.0 * np.pi * np.arange(tube) / tube  # around the tube: from the top, outward first
    nr, ny = np.sin(psi), np.cos(psi)
    return _revolve(major + minor * nr, minor * ny, nr, ny, slices, wrap=True)


def faceted(mesh: Mesh) -> Mesh:
    """Flat-shading copy: 3 unshared vertices per triangle, each with the triangle's geometric unit
    normal (object space); zero-area triangles get (0, 0, 0). Triangle order and winding are kept."""
    corners = mesh.indices.reshape(-1)
    normals = np.repeat(_face_normals(mesh.positions, mesh.indices), 3, axis=0)
    return Mesh(mesh.positions[corners], normals, np.arange(corners.size).reshape(-1, 3), mesh.texcoords[corners])


# --------------------------------------------------------------------------------------------------
# user data


def _as_array(value, field: str, kinds: str, name: str, width: int = 3) -> np.ndarray:
    try:
        array = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nested lists and the like
        raise InputError(f"not a numeric array ({exc})", file=name, field=field) from None
    if array.dtype.kind not in kinds:
        raise InputError(f"expected {'integers' if kinds == 'iu' else 'numbers'}, got dtype {array.dtype}",
                         file=name, field=field)
    if array.ndim != 2 or array.shape[1] != width:
        raise InputError(f"expected shape (N, {width}), got {array.shape}", file=name, field=field)
    return array


def from_arrays(positions, normals, indices, texcoords=None, *, name: str = "mesh") -> Mesh:
    """Validate user-supplied mesh data and wrap it (copied, as float32 / uint32) in a :class:`Mesh`.

    ``positions`` (V, 3) and ``normals`` (V, 3) object space, finite; ``indices`` (T, 3) integers in
    [0, V), T >= 1; ``texcoords`` (V, 2) finite, or None for all (0, 0). Normals are taken as given:
    zero-length normals and zero-area triangles are legal
    (they exercise the shaders' numerical safety). Raises :class:`InputError` with ``file=name`` and
    ``field`` naming the offending array or row (e.g. ``"indices[4]"``).
    """
    p = _as_array(positions, "positions", "iuf", name)
    n = _as_array(normals, "normals", "iuf", name)
    i = _as_array(indices, "indices", "iu", name)
    if p.shape[0] == 0:
        raise InputError("no vertices", file=name, field="positions")
    if n.shape != p.shape:
        raise InputError(f"{n.shape[0]} normals for {p.shape[0]} positions", file=name, field="normals")
    t = None if texcoords is None else _as_array(texcoords, "texcoords", "iuf", name, width=2)
    if t is not None and t.shape[0] != p.shape[0]:
        raise InputError(f"{t.shape[0]} texcoords for {p.shape[0]} positions", file=name, field="texcoords")
    for label, array in (("positions", p), ("normals", n), ("texcoords", t)):
        if array is None:
            continue
        # NaN, inf and values that overflow to inf as float32
        bad = ~(np.abs(array.astype(np.float64)) <= np.finfo(np.float32).max).all(axis=1)
        if bad.any():
            row = int(np.argmax(bad))
            raise InputError(f"not a finite float32 vector: {array[row].tolist()}",
                             file=name, field=f"{label}[{row}]")
    if i.shape[0] == 0:
        raise InputError("no triangles (need at least one)", file=name, field="indices")
    bad = ((i < 0) | (i >= p.shape[0])).any(axis=1)
    if bad.any():
        row = int(np.argmax(bad))
        raise InputError(f"vertex index out of range [0, {p.shape[0]}): {i[row].tolist()}",
                         file=name, field=f"indices[{row}]")
    return Mesh(p, n, i, np.zeros((p.shape[0], 2)) if t is None else t)
