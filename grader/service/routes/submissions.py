"""Submissions: post two shaders, poll the status and result, fetch the per-scene images, list them."""

from __future__ import annotations

import io
import json
import re
import threading
import uuid
from collections.abc import AsyncGenerator, Iterator
from contextlib import aclosing
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path, PurePath
from typing import Annotated, Any
from urllib.parse import quote, unquote_plus, unquote_to_bytes

from fastapi import APIRouter, Depends, Query, Request, Response
from fastapi.responses import FileResponse
from pydantic import ValidationError
from sqlalchemy import and_, func, or_, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, selectinload
from sqlalchemy.sql import ColumnElement
from starlette.datastructures import Headers, ImmutableMultiDict, UploadFile
from starlette.formparsers import FormParser, MultiPartException, MultiPartParser

from grader.core.errors import InputError
from grader.grading import visibility
from grader.grading.pipeline import FLIP_MEAN_KEY, flip_image
from grader.imaging.images import png_text
from grader.service import catalog
from grader.service.deps import PrincipalDep, Services, ServicesDep, SettingsDep
from grader.service.errors import APIError
from grader.service.models import PENDING_STATUSES, ImageFile, Student, Submission
from grader.service.schemas import (
    ImageKind,
    Status,
    SubmissionAccepted,
    SubmissionCreate,
    SubmissionDetail,
    SubmissionPage,
)
from grader.service.security import Principal
from grader.service.text import shown
from grader.spec.assignments import Assignment

router = APIRouter(prefix="/api/submissions", tags=["submissions"])

_ID = re.compile(r"[0-9a-f]{32}")
_SAFE_TEXT = r"^[^\x00-\x1f\x7f]*$"
_FIELDS = ("assignment", "profile", "vertex_shader", "fragment_shader")
_LABELS = {"vertex_shader": "vertex shader", "fragment_shader": "fragment shader"}
#: Serialises "count this student's pending submissions, then add one" within the server process.
_pending_lock = threading.Lock()


def body_limit(max_source_bytes: int) -> int:
    """The request body limit: two sources, room for JSON escapes (up to ~4x for newline-heavy text) and form
    overhead."""
    return 8 * max_source_bytes + 64 * 1024


# --- reading a submission ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class SubmissionInput:
    assignment: str
    profile: str
    vertex_source: str
    fragment_source: str
    vertex_name: str
    fragment_name: str


def _source(data: str | bytes, field: str, max_bytes: int) -> str:
    """The text of one shader, or a 413/422 naming the field: bounded UTF-8 text without NUL is all the
    database and the engine need; the rest (#version, compiling) is the grade's business."""
    label = _LABELS[field]
    raw = data.encode("utf-8", "surrogatepass") if isinstance(data, str) else data
    if len(raw) > max_bytes:
        raise APIError(413, f"{label} is {len(raw)} bytes, over the {max_bytes}-byte limit", field=field)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise APIError(422, f"{label} is not UTF-8 text: invalid byte 0x{raw[exc.start]:02x} at byte offset "
                            f"{exc.start} (line {line})", field=field) from None
    if "\0" in text:
        raise APIError(422, f"{label} contains a NUL byte (line {text.count(chr(10), 0, text.index(chr(0))) + 1})",
                       field=field)
    return text


def _filename(name: str | None, fallback: str) -> str:
    base = PurePath((name or "").replace("\\", "/")).name
    base = "".join(c for c in base if c.isprintable()).encode("utf-8", "ignore").decode("utf-8")[:200]
    return base or fallback


def _names(assignment: Any, profile: Any) -> tuple[str, str]:
    if not isinstance(assignment, str) or catalog.assignment(assignment) is None:
        raise APIError(422, f"unknown assignment '{shown(assignment)}': the service's are "
                            f"{', '.join(catalog.assignment_names())}", field="assignment")
    if not isinstance(profile, str) or catalog.profile(profile) is None:
        raise APIError(422, f"unknown profile '{shown(profile)}': the service's are "
                            f"{', '.join(catalog.profile_names())}", field="profile")
    return assignment, profile


async def _from_json(request: Request, max_bytes: int) -> SubmissionInput:
    try:
        raw = json.loads(await request.body())
    except ValueError as exc:  # UnicodeDecodeError included
        raise APIError(400, f"the body is not valid JSON: {shown(exc, 200)}") from None
    except RecursionError:
        raise APIError(400, "the body is not a submission: JSON nested too deeply") from None
    try:
        body = SubmissionCreate.model_validate(raw)
    except ValidationError as exc:
        first = exc.errors(include_url=False)[0]
        field = ".".join(str(p) for p in first["loc"]) or None
        raise APIError(422, f"{field + ': ' if field else ''}{shown(first['msg'], 200)}", field=field) from None
    assignment, profile = _names(body.assignment, body.profile)
    return SubmissionInput(assignment, profile, _source(body.vertex_shader, "vertex_shader", max_bytes),
                           _source(body.fragment_shader, "fragment_shader", max_bytes),
                           "vertex shader", "fragment shader")


class _RawForm(ImmutableMultiDict[str, bytes | UploadFile]):
    """A form as the parsers below read it: a text field's value is its bytes, a file part an UploadFile
    (Starlette's FormData, whose text values are str)."""

    async def close(self) -> None:  # as FormData.close
        for _key, value in self.multi_items():
            if isinstance(value, UploadFile):
                await value.close()


class _RawMultiPartParser(MultiPartParser):
    """Starlette's multipart parser, but a text field's value stays bytes (Starlette falls back to Latin-1 for
    bytes that are not UTF-8: mojibake accepted silently); `_text` decodes it strictly."""

    def __init__(self, headers: Headers, stream: AsyncGenerator[bytes, None], **limits: int) -> None:
        super().__init__(headers, stream, **limits)
        self.raw_items: list[tuple[str, bytes | UploadFile]] = []

    async def read(self) -> _RawForm:
        await self.parse()  # fills raw_items (Starlette's own items hold the file parts only)
        return _RawForm(self.raw_items)

    def on_part_end(self) -> None:
        part = self._current_part
        if part.file is None:
            self.raw_items.append((part.field_name, bytes(part.data)))
        else:
            super().on_part_end()
            self.raw_items.append((part.field_name, part.file))


class _RawFormParser(FormParser):
    """Starlette's url-encoded parser, but values stay bytes (Starlette replaces bad UTF-8 with U+FFFD)."""

    def __init__(self, headers: Headers, stream: AsyncGenerator[bytes, None], **limits: int) -> None:
        super().__init__(headers, stream, **limits)
        self.raw_items: list[tuple[str, bytes | UploadFile]] = []

    async def read(self) -> _RawForm:
        await self.parse()  # fills raw_items (Starlette's own items stay empty)
        return _RawForm(self.raw_items)

    def on_field_end(self) -> None:
        self._current_fields += 1
        if self._current_fields > self.max_fields:
            raise MultiPartException(f"Too many fields. Maximum number of fields is {self.max_fields}.")
        name = unquote_plus(self._field_name.decode("latin-1"))
        self.raw_items.append((name, unquote_to_bytes(bytes(self._field_value).replace(b"+", b" "))))


async def _parse_form(request: Request, media_type: str, max_bytes: int) -> _RawForm:
    try:
        async with aclosing(request.stream()) as stream:
            if media_type == "multipart/form-data":
                return await _RawMultiPartParser(request.headers, stream, max_files=2, max_fields=8,
                                                 max_part_size=body_limit(max_bytes)).read()
            return await _RawFormParser(request.headers, stream, max_fields=8,
                                        max_part_size=body_limit(max_bytes)).read()
    except MultiPartException as exc:
        raise APIError(400, f"malformed form: {shown(exc.message, 200)}") from None


def _text(value: str | bytes, field: str) -> str:
    """A form text field's bytes as text, or a 422 naming the field (as a file part that is not UTF-8 gets)."""
    if not isinstance(value, bytes):
        return value
    try:
        return value.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise APIError(422, f"{field} is not UTF-8 text: invalid byte 0x{value[exc.start]:02x} at byte offset "
                            f"{exc.start}", field=field) from None


async def _from_form(request: Request, media_type: str, max_bytes: int) -> SubmissionInput:
    form = await _parse_form(request, media_type, max_bytes)
    try:
        return await _form_input(form, max_bytes)
    finally:
        await form.close()


def _required(form: _RawForm, key: str) -> bytes | UploadFile:
    value = form.get(key)
    if value is None:
        raise APIError(422, f"missing form field '{key}'", field=key)
    return value


async def _form_input(form: _RawForm, max_bytes: int) -> SubmissionInput:
    unknown = [k for k in form.keys() if k not in _FIELDS]
    if unknown:
        raise APIError(422, f"unknown form field '{shown(unknown[0])}': expected {', '.join(_FIELDS)}",
                       field=shown(unknown[0]))
    for key in ("assignment", "vertex_shader", "fragment_shader"):
        _required(form, key)
    raw_assignment, raw_profile = _required(form, "assignment"), form.get("profile", catalog.DEFAULT_PROFILE)
    if isinstance(raw_assignment, UploadFile) or isinstance(raw_profile, UploadFile):
        raise APIError(422, "assignment and profile are text fields, not files",
                       field="assignment" if isinstance(raw_assignment, UploadFile) else "profile")
    assignment, profile = _names(_text(raw_assignment, "assignment"), _text(raw_profile, "profile"))
    sources: dict[str, str] = {}
    names: dict[str, str] = {}
    for key in ("vertex_shader", "fragment_shader"):
        value = _required(form, key)
        if isinstance(value, UploadFile):
            data = await value.read(max_bytes + 1)
            names[key] = _filename(value.filename, _LABELS[key])
        else:
            data, names[key] = value, _LABELS[key]
        sources[key] = _source(data, key, max_bytes)  # bytes: decoded strictly, a 422 naming the field
    return SubmissionInput(assignment, profile, sources["vertex_shader"], sources["fragment_shader"],
                           names["vertex_shader"], names["fragment_shader"])


def _rate_limited(principal: PrincipalDep, services: ServicesDep) -> Iterator[Principal]:
    """Counts a student's post before its body is read (a student over the limit is refused at once), and
    takes it back if the post is refused after all (bad input, too many pending): only accepted submissions
    use up the per-minute budget."""
    if principal.is_instructor:
        yield principal
        return
    if not principal.active:
        raise _deactivated()
    stamp = services.limiter.hit(principal.student_id)
    try:
        yield principal
    except BaseException:
        services.limiter.forget(principal.student_id, stamp)
        raise


def _deactivated() -> APIError:
    return APIError(403, "the instructor has deactivated your account: you cannot submit any more (your earlier "
                         "submissions and results stay readable)")


async def read_submission(request: Request, settings: SettingsDep) -> SubmissionInput:
    media_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if media_type == "application/json":
        return await _from_json(request, settings.max_source_bytes)
    if media_type in ("multipart/form-data", "application/x-www-form-urlencoded"):
        return await _from_form(request, media_type, settings.max_source_bytes)
    raise APIError(415, f"unsupported content type '{shown(media_type)}': send application/json, "
                        f"multipart/form-data or application/x-www-form-urlencoded")


_MULTIPART_SCHEMA: dict[str, Any] = {
    "type": "object",
    "required": ["assignment", "vertex_shader", "fragment_shader"],
    "properties": {
        "assignment": {"type": "string", "description": "one of the service's assignments", "examples": ["ambient"]},
        "profile": {"type": "string", "description": "interface profile", "default": "pv227"},
        "vertex_shader": {"type": "string", "format": "binary", "description": "the vertex shader file"},
        "fragment_shader": {"type": "string", "format": "binary", "description": "the fragment shader file"},
    },
}
_FORM_SCHEMA: dict[str, Any] = {**_MULTIPART_SCHEMA, "properties": {
    **_MULTIPART_SCHEMA["properties"],
    "vertex_shader": {"type": "string", "description": "GLSL source of the vertex shader"},
    "fragment_shader": {"type": "string", "description": "GLSL source of the fragment shader"},
}}
_ERRORS = {
    400: {"description": "malformed body"},
    401: {"description": "missing or unknown token"},
    403: {"description": "the student is deactivated"},
    404: {"description": "no such submission (or not yours)"},
    413: {"description": "a source or the body is too large"},
    415: {"description": "neither JSON nor a form"},
    422: {"description": "unknown assignment or profile, not UTF-8, missing field"},
    429: {"description": "too many submissions per minute, too many pending, or the assignment's daily budget "
                         "is used up"},
}


def _pick(*codes: int) -> dict[int | str, dict[str, Any]]:
    return {code: _ERRORS[code] for code in codes}


@router.post("", status_code=202, response_model=SubmissionAccepted,
             responses=_pick(400, 401, 403, 413, 415, 422, 429),
             openapi_extra={"requestBody": {"required": True, "content": {
                 "application/json": {"schema": SubmissionCreate.model_json_schema()},
                 "multipart/form-data": {"schema": _MULTIPART_SCHEMA},
                 "application/x-www-form-urlencoded": {"schema": _FORM_SCHEMA},
             }}})
def create_submission(principal: Annotated[Principal, Depends(_rate_limited, scope="function")],
                      body: Annotated[SubmissionInput, Depends(read_submission)],
                      services: ServicesDep, response: Response) -> SubmissionAccepted:
    """Queue a submission for grading; poll the returned URL for its status and result."""
    sid = uuid.uuid4().hex
    limit = services.settings.max_pending_per_student
    with _pending_lock, services.db.write() as session:
        if not principal.is_instructor:
            student_id = principal.student_id
            if student_id is None:
                raise RuntimeError("a student principal without a student id")
            if not session.scalar(select(Student.active).where(Student.id == student_id)):
                raise _deactivated()  # deactivated since the token was checked
            pending = _count(session, Submission.student_id == student_id, Submission.status.in_(PENDING_STATUSES))
            if pending >= limit:
                raise APIError(429, f"you have {pending} submissions waiting to be graded (at most {limit}): "
                                    f"wait until one is done")
            _check_daily_budget(session, student_id, body.assignment)
        session.add(Submission(id=sid, student_id=principal.student_id, assignment=body.assignment,
                               profile=body.profile, vertex_source=body.vertex_source,
                               fragment_source=body.fragment_source, vertex_name=body.vertex_name,
                               fragment_name=body.fragment_name, status="queued"))
    services.queue.notify(sid)  # committed above: the answer promises it is in the queue
    poll = f"/api/submissions/{sid}"
    response.headers["Location"] = poll
    return SubmissionAccepted(id=sid, status="queued", poll=poll)


def _count(session: Session, *where: ColumnElement[bool]) -> int:
    """How many submissions match (COUNT gives one row)."""
    return session.execute(select(func.count()).select_from(Submission).where(*where)).scalar_one()


def _check_daily_budget(session: Session, student_id: int, assignment_name: str,
                        now: datetime | None = None) -> None:
    """A 429 naming the budget and when it resets once the student has made the assignment's
    `daily_submissions` today (UTC days; every stored submission counts, whatever its status)."""
    assignment = catalog.assignment(assignment_name)  # checked by _names; None: its file is gone since
    budget = assignment.daily_submissions if assignment is not None else None
    if budget is None:
        return
    now = now or datetime.now(UTC)
    day = now.astimezone(UTC).replace(hour=0, minute=0, second=0, microsecond=0)
    made = _count(session, Submission.student_id == student_id, Submission.assignment == assignment_name,
                  Submission.created_at >= day)
    if made >= budget:
        resets = day + timedelta(days=1)
        raise APIError(429, f"you have made {made} submissions to '{assignment_name}' today, its daily budget of "
                            f"{budget}: the next one is possible from {resets:%Y-%m-%d %H:%M} UTC",
                       headers={"Retry-After": str(max(1, int((resets - now).total_seconds())))})


# --- reading submissions ----------------------------------------------------------------------------------

def _visible_submission(session: Session, principal: Principal, submission_id: str) -> Submission:
    sub = session.get(Submission, submission_id) if _ID.fullmatch(submission_id) else None
    if sub is None or (not principal.is_instructor and sub.student_id != principal.student_id):
        raise APIError(404, f"no submission '{shown(submission_id)}'"
                            + ("" if principal.is_instructor else " among yours"))
    return sub


def _image_url(submission_id: str, scene: str, kind: str) -> str:
    return f"/api/submissions/{submission_id}/scenes/{quote(scene, safe='')}/{kind}.png"


def present_result(data: dict[str, Any], submission_id: str, *, instructor: bool, assignment: Assignment | None,
                   now: datetime | None = None) -> dict[str, Any]:
    """The stored grade record as a client may see it: image paths become URLs. The instructor gets the whole
    record plus `hidden` (what students are shown of the hidden scenes now); a student gets the student view
    of grader.grading.visibility (hidden scenes only as the choice of `assignment` -- the current file, None when it
    is gone: nothing -- allows, never their images)."""
    if instructor:
        data = {**data, "hidden": visibility.hidden_block(data, assignment, now)}
    else:
        data = visibility.student_result(data, assignment, now)
    scenes = []
    for scene in data.get("scenes", []):
        if scene.get("visibility") == "hidden" and not instructor:
            scenes.append(scene)  # anonymous, without images (visibility.student_result)
            continue
        kinds = list(scene.get("images") or {})
        if "reference" in kinds and "student" in kinds and "flip" not in kinds:
            kinds.append("flip")  # made when first asked for (get_image)
        scenes.append({**scene, "images": {kind: _image_url(submission_id, scene["name"], kind)
                                           for kind in kinds}})
    return {**data, "scenes": scenes}


def _summary(sub: Submission, principal: Principal | None = None) -> dict[str, Any]:
    score = sub.score
    if principal is not None and not principal.is_instructor and score is not None and sub.result is not None:
        score = visibility.student_score(sub.result.data, catalog.assignment(sub.assignment))
    return {"id": sub.id, "student": sub.student.name if sub.student else None, "assignment": sub.assignment,
            "profile": sub.profile, "status": sub.status, "score": score, "created_at": sub.created_at,
            "finished_at": sub.finished_at}


@router.get("/{submission_id}", response_model=SubmissionDetail, responses=_pick(401, 404))
def get_submission(submission_id: str, principal: PrincipalDep, services: ServicesDep) -> dict[str, Any]:
    """Report a submission's status and, once it is done, its result object."""
    with services.db.session() as session:  # closed before the answer is sent (see deps.py)
        sub = _visible_submission(session, principal, submission_id)
        position = None
        if sub.status == "queued":
            position = session.scalar(select(func.count()).select_from(Submission).where(
                Submission.status == "queued",
                or_(Submission.created_at < sub.created_at,
                    and_(Submission.created_at == sub.created_at, Submission.id < sub.id))))
        result = None
        if sub.status not in PENDING_STATUSES and sub.result is not None:
            result = present_result(sub.result.data, sub.id, instructor=principal.is_instructor,
                                    assignment=catalog.assignment(sub.assignment))
        return {**_summary(sub, principal), "claimed_at": sub.claimed_at, "attempts": sub.attempts,
                "queue_position": position, "vertex_shader": sub.vertex_source,
                "fragment_shader": sub.fragment_source, "vertex_name": sub.vertex_name,
                "fragment_name": sub.fragment_name, "result": result}


@router.get("/{submission_id}/scenes/{scene}/{image}.png", response_class=FileResponse,
            responses={200: {"content": {"image/png": {}}, "description": "the PNG"}, **_pick(401, 404)})
def get_image(submission_id: str, scene: str, image: ImageKind, principal: PrincipalDep,
              services: ServicesDep) -> Response:
    """Fetch one scene image of a graded submission: reference, student, diff or flip.

    The flip image (the FLIP perceptual error map) is made from the reference and student images the first
    time it is asked for, then kept; its response carries the map's mean in `X-FLIP-Mean`."""
    missing = APIError(404, f"no {image} image of scene '{shown(scene)}' in this submission", field="scene")
    with services.db.session() as session:  # closed before the file is sent (see deps.py)
        sub = _visible_submission(session, principal, submission_id)
        if sub.result is None:
            raise missing
        sid = sub.id
        shown_as = {s.get("name"): s.get("visibility") for s in sub.result.data.get("scenes", [])}
        if scene not in shown_as or (shown_as[scene] == "hidden" and not principal.is_instructor):
            raise missing
        found = _stored_image(session, services, sid, scene, image)
        if found is None and image == "flip":
            sources = (_stored_image(session, services, sid, scene, "reference"),
                       _stored_image(session, services, sid, scene, "student"))
    if found is None and image == "flip":
        found = _make_flip(services, sid, scene, *sources)
    if found is None:
        raise missing
    _path, content = found
    headers = {"Cache-Control": "private, max-age=86400"}
    if image == "flip" and (mean := png_text(content if isinstance(content, Path) else io.BytesIO(content))
                            .get(FLIP_MEAN_KEY)) is not None:
        headers["X-FLIP-Mean"] = mean
    if isinstance(content, Path):
        return FileResponse(content, media_type="image/png", headers=headers)
    return Response(content, media_type="image/png", headers=headers)


def _stored_image(session: Session, services: Services, submission_id: str, scene: str,
                  kind: str) -> tuple[str, Path | bytes] | None:
    """A stored image's image_files path and its file (local store) or bytes (database store)."""
    row = session.scalar(select(ImageFile).where(ImageFile.submission_id == submission_id, ImageFile.scene == scene,
                                                 ImageFile.kind == kind))
    content = services.store.read(session, row.path) if row is not None else None
    return None if row is None or content is None else (row.path, content)


def _make_flip(services: Services, submission_id: str, scene: str, reference: tuple[str, Path | bytes] | None,
               student: tuple[str, Path | bytes] | None) -> tuple[str, Path | bytes] | None:
    """Make, store and record a scene's FLIP map from its stored reference and student PNGs (None: not both
    there). Two requests at once may both make it: each file write is whole and the unique row is kept once."""
    if reference is None or student is None:
        return None

    def data(content: Path | bytes) -> bytes:
        return content.read_bytes() if isinstance(content, Path) else content

    try:
        png, _mean = flip_image(data(reference[1]), data(student[1]))
    except InputError as err:
        raise APIError(404, f"no flip image of scene '{shown(scene)}': {err}", field="scene") from err
    stored = services.store.write_beside(student[0], "flip", png)
    try:
        with services.db.write() as s:
            s.add(ImageFile(submission_id=submission_id, scene=scene, kind="flip", path=stored.path,
                            size_bytes=len(png)))
            s.add_all(services.store.blobs([stored]))
    except IntegrityError:
        pass  # made by a request at the same time; the file is the same image
    if stored.data is not None:
        return stored.path, stored.data
    return stored.path, services.store.path(stored.path)


@router.get("", response_model=SubmissionPage, responses=_pick(401))
def list_submissions(
    principal: PrincipalDep, services: ServicesDep,
    assignment: Annotated[str | None, Query(max_length=100, pattern=_SAFE_TEXT)] = None,
    student: Annotated[str | None, Query(max_length=100, pattern=_SAFE_TEXT,
                                         description="a student's name (the instructor's filter)")] = None,
    status: Status | None = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
) -> dict[str, Any]:
    """List submissions, newest first: all of them for the instructor, a student's own for a student."""
    where = []
    if not principal.is_instructor:
        where.append(Submission.student_id == principal.student_id)
    if assignment is not None:
        where.append(Submission.assignment == assignment)
    if student is not None:
        where.append(Submission.student_id.in_(select(Student.id).where(Student.name == student)))
    if status is not None:
        where.append(Submission.status == status)
    with services.db.session() as session:  # closed before the answer is sent (see deps.py)
        total = session.scalar(select(func.count()).select_from(Submission).where(*where))
        query = select(Submission).where(*where).order_by(Submission.created_at.desc(), Submission.id.desc())
        if not principal.is_instructor:  # a student's scores come from the stored records (visibility.student_score)
            query = query.options(selectinload(Submission.result))
        rows = session.scalars(query.limit(limit).offset(offset)).all()
        items = [_summary(s, principal) for s in rows]
    return {"items": items, "total": total, "limit": limit, "offset": offset}
