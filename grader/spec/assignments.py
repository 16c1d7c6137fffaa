"""Assignment files (`assignments/*.toml`): a lighting model, weighted scenes, tolerances."""

from __future__ import annotations

from datetime import date, datetime
from functools import cached_property
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from grader.core.errors import InputError
from grader.core.resources import builtin_or_file, data_dir
from grader.core.tomlfile import read_toml
from grader.core.validation import field_messages
from grader.imaging.compare import DEFAULT_THRESHOLD
from grader.spec.conventions import LECTURE, Conventions
from grader.spec.scene import LightingModel, ModelName, Scene, builtin_scene_paths, load_scene

ASSIGNMENTS_DIR = data_dir("assignments")


class AssignmentError(InputError):
    """An assignment file is missing, malformed or fails validation."""


class Tolerances(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    threshold: float = Field(DEFAULT_THRESHOLD, gt=0.0, lt=1.0,
                             description="per-pixel tolerance in display units (0..1) after 3x3 edge tolerance")
    pass_fraction: float = Field(0.002, ge=0.0, lt=1.0, description="fraction of pixels over threshold for 100")
    fail_fraction: float = Field(0.30, gt=0.0, le=1.0, description="fraction of pixels over threshold for 0")
    penalise_out_of_range: bool = Field(False, description="the assignment asks students to clamp to [0, 1]")


class AssignmentScene(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    scene: str = Field(description="built-in scene name, or a path relative to the assignment file")
    weight: float = Field(1.0, gt=0.0)
    visibility: Literal["visible", "hidden"] = "visible"


#: What a student sees of the hidden scenes (grader.grading.visibility): nothing, one pass/fail bit for all of them
#: together, or each one's score (under an anonymous name, without metrics, diagnosis, notes or images).
HiddenView = Literal["nothing", "pass_fail", "scores"]
HIDDEN_VIEWS: tuple[str, ...] = ("nothing", "pass_fail", "scores")


class Assignment(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    title: str
    description: str = ""
    model: ModelName = Field(description="lighting model asked for, SHADING/SPECULAR")
    tolerances: Tolerances = Tolerances()
    conventions: Conventions = Field(LECTURE, description="lighting conventions (grader/spec/conventions.py); "
                                                          "default: the lecture's formulas")
    scenes: list[AssignmentScene] = Field(min_length=1)
    hidden_view: HiddenView = Field("pass_fail", description="what students see of the hidden scenes")
    hidden_release: datetime | None = Field(None, description="before this time (with a time zone) students see "
                                                              "nothing of the hidden scenes")
    hidden_pass_score: float = Field(100.0, ge=0.0, le=100.0,
                                     description="pass_fail: passed when every hidden scene scores at least this")
    daily_submissions: int | None = Field(None, ge=1, description="submissions a student may make to this "
                                                                  "assignment per UTC day (the service)")
    base_dir: Path = Field(ASSIGNMENTS_DIR, exclude=True)

    @field_validator("hidden_release", mode="before")
    @classmethod
    def _aware(cls, value):
        if isinstance(value, str):
            try:
                value = datetime.fromisoformat(value)
            except ValueError:
                raise ValueError(f"'{value}' is not a date and time such as 2027-01-15T00:00:00Z") from None
        if isinstance(value, date) and not isinstance(value, datetime):
            raise ValueError("a date alone is ambiguous: give a date, time and time zone such as "
                             "2027-01-15T00:00:00Z")
        if isinstance(value, datetime) and value.utcoffset() is None:
            raise ValueError("the time has no time zone: write it as 2027-01-15T00:00:00Z or with an offset "
                             "such as 2027-01-15T00:00:00+01:00")
        return value

    def hidden_released(self, now: datetime) -> bool:
        """Whether the hidden scenes' results are released at `now` (an aware datetime)."""
        return self.hidden_release is None or now >= self.hidden_release

    @property
    def hidden_scene_count(self) -> int:
        return sum(entry.visibility == "hidden" for entry in self.scenes)

    @property
    def lighting_model(self) -> LightingModel:
        """The model asked for, under the assignment's conventions."""
        return LightingModel.parse(self.model).model_copy(update={"conventions": self.conventions})

    @cached_property
    def loaded_scenes(self) -> list[tuple[AssignmentScene, Scene]]:
        """Each entry with its scene; scene names must be unique within an assignment."""
        builtins = builtin_scene_paths()
        out = []
        for i, entry in enumerate(self.scenes):
            path = builtins.get(entry.scene) or (self.base_dir / entry.scene)
            if not path.exists():
                raise AssignmentError(f"unknown scene '{entry.scene}': not a built-in scene nor a file",
                                      file=self.name, field=f"scenes[{i}].scene")
            out.append((entry, load_scene(path)))
        names = [s.name for _, s in out]
        if len(set(names)) != len(names):
            raise AssignmentError("scene names must be unique", file=self.name, field="scenes")
        if self.conventions.spot_edge == "smooth":
            for i, (_, scene) in enumerate(out):
                for k, light in enumerate(scene.lights):
                    if light.type == "spot" and light.spot_inner_deg is None:
                        raise AssignmentError(
                            f"conventions.spot_edge is \"smooth\" but spot light lights[{k}] of scene "
                            f"'{scene.name}' has no spot_inner_deg (the inner cone, less than its spot_cutoff_deg "
                            f"{light.spot_cutoff_deg:g})", file=self.name, field=f"scenes[{i}].scene")
        return out


def load_assignment(path: str | Path) -> Assignment:
    path = Path(path)
    data = read_toml(path, AssignmentError, "assignment")
    data.setdefault("name", path.stem)
    try:
        assignment = Assignment.model_validate({**data, "base_dir": path.resolve().parent})
    except ValidationError as err:
        field, msg = field_messages(err)[0]
        raise AssignmentError(msg, file=str(path), field=field) from None
    assignment.loaded_scenes  # noqa: B018 - validate scene references at the edge
    return assignment


def builtin_assignments() -> dict[str, Path]:
    return {p.stem: p for p in sorted(ASSIGNMENTS_DIR.glob("*.toml"))}


def resolve_assignment(name_or_path: str | Path) -> Assignment:
    """A built-in assignment by name, or an assignment file by path."""
    return load_assignment(builtin_or_file(name_or_path, builtin_assignments(), "assignment", AssignmentError))
