"""Lighting conventions: the choices a course's formulas make that the lecture makes one way and tutorials another.

An assignment names them in a `[conventions]` table (grader/spec/assignments.py); the default of each is the
PV227 lecture's, so an assignment without the table grades exactly as before. They travel with the lighting
model (`LightingModel.conventions`), and each non-default one is one `#define` of the reference program
(`defines()`), so a program compiles only the convention it uses; the float64 oracle (grader/engine/oracle.py)
implements each independently, and the mistake library (grader/grading/mistakes.py) says which mistakes exist
under which conventions.

- `specular_gating`: `n_dot_l` (lecture): the specular term only where N.L > 0; `none`: wherever its cosine
  is positive (most tutorials: LearnOpenGL, the Cookbook, lighthouse3d's per-pixel shaders).
- `spot_edge`: `hard` (lecture): c > cos(cutoff) ? c^exponent : 0; `smooth` (LearnOpenGL): the light fades
  from the inner to the outer cone, clamp((c - cos(outer)) / (cos(inner) - cos(outer)), 0, 1) * c^exponent,
  with c = dot(-L, spot_direction), outer = `spot_cutoff_deg`, inner = `spot_inner_deg` of the scene's light
  (exponent 0 is LearnOpenGL's formula exactly).
- `renormalize`: `vertex_and_fragment` (lecture): after the normal matrix in the vertex shader and again after
  interpolation; `fragment`: only where the lighting is computed. Per-fragment shading then interpolates the
  normal matrix's output as it is (LearnOpenGL); per-vertex shading (flat, Gouraud) lights in the vertex
  shader, where the normal is normalised either way, so there the two are the same.
- `two_sided`: false (lecture): every face is lit with its normal; true: back faces (gl_FrontFacing false)
  are lit with the flipped normal (the Cookbook's two-sided shading; per-vertex shading computes a front and
  a back colour and the fragment picks one).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from grader.core.errors import InputError
from grader.core.validation import field_messages

SpecularGating = Literal["n_dot_l", "none"]
SpotEdge = Literal["hard", "smooth"]
Renormalize = Literal["vertex_and_fragment", "fragment"]


class Conventions(BaseModel):
    """The lighting conventions an assignment grades by; every default is the lecture's."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)  # two_sided = "yes" is an error

    specular_gating: SpecularGating = Field(
        "n_dot_l", description="n_dot_l: specular only where N.L > 0 (lecture); none: not gated")
    spot_edge: SpotEdge = Field(
        "hard", description="hard: c > cos(cutoff) ? c^exponent : 0 (lecture); smooth: fades from the "
                            "inner cone (spot_inner_deg) to the outer (spot_cutoff_deg)")
    renormalize: Renormalize = Field(
        "vertex_and_fragment", description="where normals are normalised: vertex_and_fragment (lecture) or "
                                           "fragment (only where they are lit)")
    two_sided: bool = Field(False, description="back faces lit with the flipped normal")

    @property
    def is_lecture(self) -> bool:
        return self == LECTURE

    def changes(self) -> dict[str, object]:
        """The conventions that differ from the lecture's, by field name (in field order)."""
        return {k: v for k, v in self.model_dump().items() if v != getattr(LECTURE, k)}

    def describe(self) -> str:
        """'specular_gating=none, two_sided=true' for the non-default ones; '' for the lecture's."""
        return ", ".join(f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in self.changes().items())

    def defines(self) -> dict[str, str]:
        """The reference program's #defines for these conventions (none for the lecture's)."""
        d: dict[str, str] = {}
        if self.specular_gating == "none":
            d["SPECULAR_UNGATED"] = ""
        if self.spot_edge == "smooth":
            d["SPOT_SMOOTH"] = ""
        if self.renormalize == "fragment":
            d["RENORMALIZE_FRAGMENT_ONLY"] = ""
        if self.two_sided:
            d["TWO_SIDED"] = ""
        return d


LECTURE = Conventions()
"""The PV227 lecture's conventions: gated specular, hard spot edge, renormalised in both stages, one-sided."""


def parse_conventions(items: list[str], *, source: str = "--convention") -> Conventions:
    """Conventions from `NAME=VALUE` strings (the command line): `two_sided=true`, `spot_edge=smooth`.
    Raises InputError naming the item and the choices."""
    data: dict[str, object] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name, value = name.strip(), value.strip()
        if not sep or not name:
            raise InputError(f"'{item}' is not NAME=VALUE; conventions are {', '.join(Conventions.model_fields)}",
                             field=source)
        data[name] = {"true": True, "false": False}.get(value.lower(), value) if name == "two_sided" else value
    try:
        return Conventions.model_validate(data)
    except ValidationError as err:
        field, msg = field_messages(err)[0]
        raise InputError(msg, field=f"{source} {field}") from None


__all__ = ["Conventions", "LECTURE", "SpecularGating", "SpotEdge", "Renormalize", "parse_conventions"]
