"""Scene objects turned into meshes and matrices (float64 on the CPU; float32 only when uploaded)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from grader.engine import meshes
from grader.engine.meshes import Mesh
from grader.spec.scene import MeshSpec, SceneObject


@dataclass(frozen=True)
class ObjectGeometry:
    key: str  # identifies the mesh (its spec), for GPU buffer caches
    mesh: Mesh  # object space
    model: np.ndarray  # object -> world, 4x4 float64
    model_it: np.ndarray  # inverse transpose of model's upper 3x3: the normal matrix, float64


@lru_cache(maxsize=64)
def _mesh_from_json(spec_json: str) -> Mesh:
    from grader.spec.scene import SceneObject as _SO

    return build_mesh(_SO.model_validate_json(spec_json).mesh)


def build_mesh(spec: MeshSpec) -> Mesh:
    """The procedural (or inline) mesh a spec describes, with smooth or faceted normals."""
    if spec.kind == "inline":
        return meshes.from_arrays(spec.positions, spec.normals, spec.indices, spec.texcoords)
    if spec.kind == "sphere":
        mesh = meshes.sphere(spec.stacks, spec.slices)
    elif spec.kind == "pawn":
        mesh = meshes.pawn(spec.tessellation)
    elif spec.kind == "plane":
        mesh = meshes.plane(spec.size, spec.tessellation)
    elif spec.kind == "cube":
        mesh = meshes.cube(spec.tessellation, spec.size)
    else:
        mesh = meshes.torus(spec.major_radius, spec.minor_radius, spec.tessellation)
    return meshes.faceted(mesh) if spec.normals == "faceted" else mesh


def object_geometry(obj: SceneObject) -> ObjectGeometry:
    key = SceneObject(mesh=obj.mesh).model_dump_json()
    model = obj.transform.matrix()
    return ObjectGeometry(key, _mesh_from_json(key), model, np.linalg.inv(model[:3, :3]).T)
