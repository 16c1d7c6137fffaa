"""The result object, typed: what `grader grade --json` prints, the service stores and returns, and the class
exports, reports and insights read (docs/results.md, whose field table `results_table()` renders).

`GradeRecord` is the instructor's record (with `visible`), `StudentResult` the student view
(grader.grading.visibility: `visible` left out, `hidden` added) and `ResultObject` either of them, as the service
answers. The field order is that of the JSON, unchanged from the dicts these models replace, and every model
allows extra fields and gives defaults to what older stored results lack, so stored records validate leniently
and whatever the engine adds reaches clients unchanged.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal, cast, get_args

from pydantic import BaseModel, ConfigDict, Field, GetJsonSchemaHandler, SerializerFunctionWrapHandler, model_serializer
from pydantic.json_schema import JsonSchemaValue
from pydantic_core import CoreSchema

__all__ = ["FINAL_STATUSES", "CompileDiagnostic", "CompileInfo", "GradeRecord", "HiddenInfo", "HiddenView",
           "ResultObject", "SceneDiagnosis", "SceneResult", "SceneTerms", "Status", "StudentResult", "TermShare",
           "TimingInfo", "VisibleInfo", "results_table", "terms_table"]

#: A final status: how grading ended (the service adds `queued` and `running` before it).
Status = Literal["graded", "compile_error", "timeout", "crashed", "invalid"]
FINAL_STATUSES: tuple[Status, ...] = get_args(Status)
#: What a student is shown of the hidden scenes (an assignment's `hidden_view`).
HiddenView = Literal["nothing", "pass_fail", "scores"]
Visibility = Literal["visible", "hidden"]

_STATUS_MEANING = (
    "`graded` · `compile_error` (compile or link failed, or the program does not match its interface profile: "
    "`compile.errors` of stage `interface`) · `timeout` (the student's program -- its compile, link and draws on "
    "every scene, not the grader's own work -- took longer than the time limit; infinite loops are real) · "
    "`crashed` (the sandboxed worker died, e.g. out of memory, or the grader's own work could not finish before "
    "every scene was scored) · `invalid` (the sources break a limit: size, UTF-8, `#version`; or, the instructor's "
    "error, the assignment's scenes break a promise of the profile: `errors` of stage `profile`)")


class _Lenient(BaseModel):
    model_config = ConfigDict(extra="allow")


class _GivenKeys(_Lenient):
    """Writes back only the fields it was given (and its extra ones): an entry of an older or other kind keeps
    its keys. Its JSON schema is the fields' (the serializer returns the same fields)."""

    @classmethod
    def __get_pydantic_json_schema__(cls, schema: CoreSchema, handler: GetJsonSchemaHandler) -> JsonSchemaValue:
        plain = {k: v for k, v in schema.items() if k != "serialization"}  # describe the fields, not the function
        return handler(cast(CoreSchema, plain))

    @model_serializer(mode="wrap")
    def _given_keys(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        data: dict[str, Any] = handler(self)
        return {k: v for k, v in data.items() if k in self.model_fields_set or k not in type(self).model_fields}


class CompileDiagnostic(_GivenKeys):
    """One compiler, linker or interface message (a source-limit error of an `invalid` result has `file` and no
    `severity`)."""

    stage: str | None = Field(None, description="vertex, fragment, link, source or interface")
    file: str | None = Field(None, description="the file a source-limit error is in (stage `source`)")
    line: int | None = Field(None, description="1-based line in the student's file; null if unknown")
    column: int | None = Field(None, description="1-based column in source_line, when the driver gives one")
    severity: str | None = Field(None, description="error or warning")
    message: str | None = None
    source_line: str | None = Field(None, description="the text of the offending line")


class SceneDiagnosis(_GivenKeys):
    """The known mistake that explains a scene's image clearly better than the reference
    (grader.grading.diagnosis.Diagnosis)."""

    mistake_id: str
    title: str = ""
    hint: str = Field("", description="one sentence telling the student what to look at")
    error_vs_reference: float | None = None
    error_vs_variant: float | None = None
    fraction_over_threshold_vs_reference: float | None = None
    fraction_over_threshold_vs_variant: float | None = None
    alternatives: list[str] = Field([], description="ids of other mistakes that explain the image about as well")


class TermShare(_Lenient):
    """One lighting term of a scene's decomposition (grader.grading.terms, docs/terms.md)."""

    id: str = Field(description="`ambient`, `diffuse-I`, `specular-I`, or a counterpart `diffuse-back-I` (light "
                                "I's diffuse from the other side) / `specular-ungated-I` (its highlight where "
                                "N.L <= 0), I the light's index")
    kind: str = Field("", description="ambient · diffuse · specular · diffuse-back · specular-ungated")
    light: int | None = Field(None, description="the light's index; null for ambient")
    title: str = ""
    share: float | None = Field(None, description="the student's fitted share of the term (1: as the reference; "
                                                  "energy-weighted over the channels); null: not seen")
    channels: list[float | None] = Field([], description="the share per channel (r, g, b); null where the term has "
                                                         "no light in that channel")
    verdict: str = Field("", description="`as reference` · `missing` · `scaled` · `coloured` · `misplaced` · "
                                         "`not seen` (reference terms); `reshaped` (a specular term whose "
                                         "highlight is broader or narrower: share = its peak) · `undefined` (black "
                                         "or NaN where its cosine is negative: an unclamped pow()) (specular "
                                         "terms); `absent` · `extra` · `negative` (counterparts)")
    sentence: str = Field("", description="one sentence for the student")


class SceneTerms(_Lenient):
    """A scene's term decomposition: the student's image fitted by the reference's terms."""

    terms: list[TermShare] = []
    blamed: list[str] = Field([], description="ids of the terms that differ from the reference, the change that "
                                              "explains most first, and `residual` when the rest is unexplained")
    summary: str = Field("", description="one line: what the decomposition blames")
    fitted_pixels: int = Field(0, description="pixels the fit used (covered in both, eroded, finite, unsaturated)")
    unexplained_fraction: float = Field(0.0, description="fraction of fitted pixels whose residual exceeds the "
                                                         "threshold")
    brighter_fraction: float = 0.0
    darker_fraction: float = 0.0
    threshold: float = 0.0
    residual: str = Field("", description="one sentence about the residual (its map is the scene's `residual` "
                                          "image)")


class CompileInfo(_Lenient):
    ok: bool = Field(description="compiled and linked")
    errors: list[CompileDiagnostic] = []
    warnings: list[CompileDiagnostic] = []
    binds_with: list[str] = Field([], description="built-in profiles a program that does not match its interface "
                                                  "profile would bind with (errors of stage 'interface')")


class SceneResult(_Lenient):
    """One scene's outcome. A student sees hidden scenes only under the `scores` choice, each with only its
    score and weight, named `hidden-1`, `hidden-2`, ..."""

    name: str
    score: float | None = Field(description="0-100")
    weight: float | None
    visibility: Visibility = "visible"
    metrics: dict[str, Any] | None = Field(None, description="grader.imaging.compare's metrics; null when not "
                                                             "rendered to the end, or a student's hidden scene")
    diagnosis: SceneDiagnosis | None = Field(None, description="the known mistake that explains the image, or null")
    terms: SceneTerms | None = Field(None, description="the image explained by the reference's lighting terms "
                                                       "(docs/terms.md): per term its fitted share and verdict, "
                                                       "what it blames; null when not computed")
    notes: list[str] = []
    images: dict[str, str] = Field({}, description="image kind -> path (grader) or URL (service) of its PNG: "
                                                    "reference, student, diff, flip, residual (of the terms' fit)")


class VisibleInfo(_Lenient):
    """The result over the visible scenes alone (the instructor's record; a student's `score`,
    `matched_model` and `duration_s` are these unless the hidden scenes' scores are shown)."""

    score: float | None = None
    matched_model: str | None = None
    matched_shading: str | None = None
    matched_specular: str | None = None
    duration_s: float | None = None


class HiddenInfo(BaseModel):
    """What a student is shown of the hidden scenes (grader.grading.visibility.hidden_block)."""

    view: HiddenView = Field(description="the choice in effect now (`nothing` before the release time)")
    chosen: HiddenView = Field(description="the assignment's choice")
    release_at: datetime | None = Field(description="when the choice takes effect; null: from the start")
    scenes: int = Field(description="how many hidden scenes the assignment has")
    pass_score: float | None = Field(description="pass_fail: each hidden scene must score at least this")
    passed: bool | None = Field(description="pass_fail, graded: every hidden scene scored at least pass_score")


class TimingInfo(_Lenient):
    """Where a grade's time went: the student's program, which the time limit measures, and the grader's own work,
    which has its own bound (docs/results.md, "Time limits")."""

    student_s: float | None = Field(None, description="seconds of the student's program: compile, link and its "
                                                      "draws on every scene (what the time limit counts)")
    grader_s: float | None = Field(None, description="seconds of the grader's own work: references, mistake "
                                                     "variants, diagnosis, model matching, images (not counted)")
    grader_bound_hit: bool = Field(False, description="the grader's own work reached its bound: the scores are "
                                                      "complete, diagnosis and model matching were left out from "
                                                      "there on (`message` says so)")


class _ResultBase(_Lenient):
    status: Status = Field(description=_STATUS_MEANING)
    assignment: str = Field(description="name of the assignment it was graded against")
    profile: str = Field(description="name of the interface profile it was graded against")
    score: float | None = Field(0.0, description="0–100: the weighted mean of the scene scores (0 unless "
                                                 "`graded`)")
    message: str = Field("", description="one human sentence for anything but a clean grade")
    compile: CompileInfo = Field(
        default_factory=lambda: CompileInfo(ok=False),
        description="`{ok, errors: [...], warnings: [...], binds_with}`; each entry `{stage, line, column, "
                    "severity, message, source_line}` with `stage` one of `vertex`, `fragment`, `link`, `source`, "
                    "`interface` (it compiled but does not match the interface profile: one error per problem, no "
                    "line; a `warning` for what is accepted anyway, e.g. a renamed only fragment output); lines are "
                    "1-based in the student's file; `binds_with`: the other built-in profiles the program binds "
                    "with when it does not match the chosen one (else `[]`)")
    scenes: list[SceneResult] = Field([], description="one per assignment scene: `{name, score, weight, "
                                                      "visibility, metrics, diagnosis, terms, notes, images}`; "
                                                      "`terms` (the lighting-term decomposition) in docs/terms.md")
    matched_model: str | None = Field(
        None, description="the reference lighting model the student's images match best, `SHADING/SPECULAR`; "
                          "either part may be `undetermined` (below); `null` when not matched (not graded, or "
                          "`match_model` off)")
    matched_shading: Literal["flat", "gouraud", "phong", "undetermined"] | None = Field(
        None, description="its shading part: `flat` · `gouraud` · `phong` · `undetermined`, or `null`")
    matched_specular: Literal["phong", "blinn-phong", "undetermined"] | None = Field(
        None, description="its specular part: `phong` · `blinn-phong` · `undetermined`, or `null`")
    grader_version: str | None = Field(None, description="the grader's version")
    duration_s: float | None = Field(None, description="seconds the grade took")
    timing: TimingInfo | None = Field(None, description="`{student_s, grader_s, grader_bound_hit}`: the student's "
                                                        "program's own seconds (compile, link, draws), the "
                                                        "grader's, and whether the grader's bound was hit; null "
                                                        "for a result not rendered, in a student's view of an "
                                                        "assignment with hidden scenes, and in older records")


_VISIBLE = ("`{score, matched_model, matched_shading, matched_specular, duration_s}` over the visible scenes "
            "alone (they are graded first); for a result without scenes the whole result's values. A student's "
            "view replaces the top-level ones with these and leaves this block out (docs/service.md, \"Access "
            "control and hidden scenes\")")
_HIDDEN = ("in the service's answers and the student's batch files only: `{view, chosen, release_at, scenes, "
           "pass_score, passed}` or null when the assignment has no hidden scene")


class GradeRecord(_ResultBase):
    """The engine's result object, the instructor's record (`grader grade --json`)."""

    visible: VisibleInfo | None = Field(None, description=_VISIBLE)


class StudentResult(_ResultBase):
    """The student view of a record (grader.grading.visibility.student_result)."""

    hidden: HiddenInfo | None = Field(None, description=_HIDDEN)


class ResultObject(_ResultBase):
    """The engine's result object (docs/results.md) as the service returns it: the instructor's record, with
    `hidden` added, or a student's view (`visible` left out)."""

    visible: VisibleInfo | None = Field(None, description="the instructor's record only: " + _VISIBLE)
    hidden: HiddenInfo | None = Field(None, description=_HIDDEN)


def results_table() -> str:
    """docs/results.md's field table, rendered from the models' fields and their descriptions (the record's
    fields, then the student view's `hidden`)."""
    fields = {**GradeRecord.model_fields, "hidden": StudentResult.model_fields["hidden"]}
    rows = ["| field | meaning |", "|---|---|"]
    rows += [f"| `{name}` | {info.description or ''} |" for name, info in fields.items()]
    return "\n".join(rows) + "\n"


def terms_table() -> str:
    """docs/terms.md's field table of a scene's `terms` block, rendered from SceneTerms and TermShare."""
    rows = ["| field | meaning |", "|---|---|"]
    rows += [f"| `{name}` | {info.description or ''} |" for name, info in SceneTerms.model_fields.items()]
    rows += [f"| `terms[].{name}` | {info.description or ''} |" for name, info in TermShare.model_fields.items()]
    return "\n".join(rows) + "\n"


if __name__ == "__main__":  # python -m grader.grading.result > the table for docs/results.md
    print(results_table(), end="")
