"""The pixel probe: what the float64 oracle knows about one pixel of a graded scene (visible scenes only)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Query
from pydantic import BaseModel, Field

from grader.core.errors import InputError
from grader.engine.oracle import probe
from grader.imaging.images import load_png
from grader.service import catalog
from grader.service.deps import PrincipalDep, ServicesDep
from grader.service.errors import APIError
from grader.service.routes.submissions import _stored_image, _visible_submission
from grader.service.text import shown

router = APIRouter(prefix="/api/submissions", tags=["submissions"])


class ProbeAnswer(BaseModel):
    """One pixel of a visible scene: the reference's and the student's value as shown, and the oracle's lighting."""

    scene: str
    x: int = Field(description="column, 0 at the left")
    y: int = Field(description="row, 0 at the top")
    reference: list[float] | None = Field(description="the reference image's value (r, g, b in 0..1, as its PNG "
                                                      "shows it); null where the reference covers nothing")
    student: list[float] | None = Field(description="the student's value (as their PNG shows it); null: not covered")
    surface: dict[str, Any] | None = Field(
        description="the float64 oracle at the surface point under the pixel centre (grader.engine.oracle.probe): "
                    "P, N, V (world space), per light L, N_dot_L, attenuation, spot_cos / spot_factor, R or H, "
                    "cos_beta, specular_factor and the terms' colours; `colour` the oracle's value; null where no "
                    "surface is under the pixel centre")


def _pixel(stored: tuple[str, Path | bytes] | None, x: int, y: int) -> list[float] | None:
    """The pixel of a stored image (its file in the local store or its bytes in the database store)."""
    if stored is None:
        return None
    try:
        rgb, coverage = load_png(stored[1], name=stored[0])
    except InputError:
        return None
    if not (0 <= y < rgb.shape[0] and 0 <= x < rgb.shape[1]) or not coverage[y, x]:
        return None
    return [round(float(v), 4) for v in rgb[y, x]]


@router.get("/{submission_id}/scenes/{scene}/probe", response_model=ProbeAnswer,
            responses={401: {"description": "missing or unknown token"},
                       403: {"description": "the instructor asked about a hidden scene: the probe is for visible "
                                            "scenes only"},
                       404: {"description": "no such submission, scene or image (or a student's hidden scene)"},
                       422: {"description": "the pixel is outside the image"}})
def probe_pixel(submission_id: str, scene: str, principal: PrincipalDep, services: ServicesDep,
                x: Annotated[int, Query(ge=0, le=65535, description="column, 0 at the left")],
                y: Annotated[int, Query(ge=0, le=65535, description="row, 0 at the top")]) -> ProbeAnswer:
    """Probe one pixel of a visible scene: reference and student values, and the oracle's lighting there."""
    missing = APIError(404, f"no scene '{shown(scene)}' to probe in this submission", field="scene")
    with services.db.session() as session:  # closed before the answer is computed
        sub = _visible_submission(session, principal, submission_id)
        if sub.result is None:
            raise missing
        stored = {s.get("name"): s.get("visibility") for s in sub.result.data.get("scenes", [])}
        assignment = catalog.assignment(sub.assignment)
        entries = {sc.name: entry for entry, sc in assignment.loaded_scenes} if assignment else {}
        if scene not in stored or scene not in entries:
            raise missing
        hidden = stored[scene] == "hidden" or entries[scene].visibility == "hidden"
        if hidden and not principal.is_instructor:
            raise missing  # a student learns nothing of a hidden scene, not even that it exists
        if hidden:
            raise APIError(403, "the probe is for visible scenes only", field="scene")
        reference_path = _stored_image(session, services, sub.id, scene, "reference")
        student_path = _stored_image(session, services, sub.id, scene, "student")
    assert assignment is not None
    spec = next(sc for _entry, sc in assignment.loaded_scenes if sc.name == scene)
    width, height = spec.image.width, spec.image.height
    if x >= width or y >= height:
        raise APIError(422, f"pixel ({x}, {y}) is outside the {width}x{height} image of '{shown(scene)}'",
                       field="x" if x >= width else "y")
    surface = probe(spec, assignment.lighting_model, x, y)
    return ProbeAnswer(scene=scene, x=x, y=y, reference=_pixel(reference_path, x, y),
                       student=_pixel(student_path, x, y), surface=surface)
