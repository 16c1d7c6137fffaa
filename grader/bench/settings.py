"""The sweep's settings: one point (Settings), the grid of points (Grid), and a scene at a point."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

AXES = ("size", "samples", "tessellation", "precision", "comparator")


@dataclass(frozen=True)
class Settings:
    """One point of the sweep. `size_px` is the image's longer side (None: the scene's own size)."""

    size_px: int | None = None
    samples: int = 1
    tessellation: float = 1.0
    precision: str = "float32"  # or "8bit"
    comparator: str = "tolerant"  # or "plain", "flip"

    def value(self, axis: str) -> str:
        v = {"size": self.size_px, "samples": self.samples, "tessellation": self.tessellation,
             "precision": self.precision, "comparator": self.comparator}[axis]
        if axis == "size":
            return "scene" if v is None else f"{v} px"
        if axis == "tessellation":
            return f"x{v:g}"
        return str(v)

    def label(self) -> str:
        return ", ".join(f"{a} {self.value(a)}" for a in AXES)

    @property
    def colour_dtype(self) -> str:
        return "f1" if self.precision == "8bit" else "f4"


DEFAULT = Settings()


@dataclass(frozen=True)
class Grid:
    size_px: tuple = (64, 128, 256, 512, 1024)
    samples: tuple = (1, 4, 16)
    tessellation: tuple = (0.5, 1.0, 2.0, 4.0, 8.0)
    precision: tuple = ("float32", "8bit")
    comparator: tuple = ("plain", "tolerant", "flip")
    ground_truth: Settings = Settings(1024, 16, 8.0)
    ground_truth_mesh: Settings = Settings(1024, 16, 1.0)
    runs: int = 3

    def points(self) -> list[tuple[str, Settings]]:
        """(axis, settings): the default first, then every other value of each axis."""
        out = [("default", DEFAULT)]
        for axis, values, name in [("size", self.size_px, "size_px"), ("samples", self.samples, "samples"),
                                   ("tessellation", self.tessellation, "tessellation"),
                                   ("precision", self.precision, "precision"),
                                   ("comparator", self.comparator, "comparator")]:
            for v in values:
                s = dataclasses.replace(DEFAULT, **{name: v})
                if s != DEFAULT:
                    out.append((axis, s))
        return out


FULL_GRID = Grid()
QUICK_GRID = Grid(size_px=(64,), samples=(1, 4), tessellation=(0.5, 1.0), ground_truth=Settings(192, 4, 2.0),
                  ground_truth_mesh=Settings(192, 4, 1.0), runs=2)

# --- scenes at a setting ------------------------------------------------------------------------------------

_TESSELLATION_FIELDS = {"sphere": (("stacks", 2, 2048), ("slices", 3, 4096)), "pawn": (("tessellation", 3, 2048),),
                        "torus": (("tessellation", 3, 2048),), "plane": (("tessellation", 1, 2048),),
                        "cube": (("tessellation", 1, 512),)}


def scene_at(scene, settings: Settings):
    """`scene` with the image's longer side at settings.size_px and its meshes' tessellation scaled."""
    from grader.spec.scene import Scene

    data = scene.model_dump(by_alias=True)
    if settings.size_px is not None:
        w, h = scene.image.width, scene.image.height
        f = settings.size_px / max(w, h)
        data["image"] = {"width": max(1, round(w * f)), "height": max(1, round(h * f))}
    if settings.tessellation != 1.0:
        for obj in data["objects"]:
            mesh = obj["mesh"]
            for name, lo, hi in _TESSELLATION_FIELDS.get(mesh["kind"], ()):
                mesh[name] = int(min(hi, max(lo, round(mesh[name] * settings.tessellation))))
    return Scene.model_validate(data)


def is_analytic(scene, model) -> bool:
    """The analytic ray cast is the ground truth of this scene: smooth spheres only, lit per fragment."""
    from grader.spec.scene import Shading

    return model.shading is Shading.PHONG and all(o.mesh.kind == "sphere" and o.mesh.normals == "smooth"
                                                  for o in scene.objects)
