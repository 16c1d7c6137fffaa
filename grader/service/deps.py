"""FastAPI dependencies: settings, who is asking, the queue and the limiter.

No dependency hands out a database session: a dependency's session would stay open until after the response
is sent, holding a pooled connection while the response waits for the event loop and a thread (an exhausted
pool under a burst of reads). Routes open `with services.db.session()` themselves, read what they need into
plain data and close it before returning."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy import select

from grader.service.config import Settings
from grader.service.db import Database
from grader.service.errors import APIError
from grader.service.limits import RateLimiter
from grader.service.metrics import ServiceMetrics
from grader.service.models import Student
from grader.service.queue import GradingQueue
from grader.service.security import Principal, hash_token, same_token
from grader.service.storage import ImageStore


@dataclass
class Services:
    """What the app's lifespan starts; kept in `app.state.services`."""

    settings: Settings
    db: Database
    store: ImageStore
    queue: GradingQueue
    limiter: RateLimiter
    instructor_token: str
    metrics: ServiceMetrics | None = None


def get_services(request: Request) -> Services:
    services = request.app.state.services  # Starlette's State holds Any
    if not isinstance(services, Services):
        raise RuntimeError("app.state.services is not set: the app's lifespan has not started")
    return services


ServicesDep = Annotated[Services, Depends(get_services)]


def get_settings(services: ServicesDep) -> Settings:
    return services.settings


SettingsDep = Annotated[Settings, Depends(get_settings)]

_bearer = HTTPBearer(auto_error=False, description="the instructor token, or a student's token")
_BEARER_CHALLENGE = {"WWW-Authenticate": "Bearer"}


def get_principal(services: ServicesDep,
                  credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]) -> Principal:
    if credentials is None:
        raise APIError(401, "missing bearer token: send 'Authorization: Bearer <token>'", headers=_BEARER_CHALLENGE)
    token = credentials.credentials
    if same_token(token, services.instructor_token):
        return Principal("instructor")
    # Its own short session, so the connection goes back to the pool at once: a request never holds one
    # connection while waiting for a second (a deadlock once the pool is exhausted by concurrent requests).
    with services.db.session() as session:
        row = session.execute(select(Student.id, Student.name, Student.active)
                              .where(Student.token_hash == hash_token(token))).first()
    if row is None:  # never issued, replaced or revoked: the same answer
        raise APIError(401, "unknown token", headers=_BEARER_CHALLENGE)
    return Principal("student", row.id, row.name, bool(row.active))


def get_optional_principal(services: ServicesDep,
                           credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]
                           ) -> Principal | None:
    return None if credentials is None else get_principal(services, credentials)


def require_instructor(principal: Annotated[Principal, Depends(get_principal)]) -> Principal:
    if not principal.is_instructor:
        raise APIError(403, "only the instructor may do this")
    return principal


PrincipalDep = Annotated[Principal, Depends(get_principal)]
OptionalPrincipalDep = Annotated[Principal | None, Depends(get_optional_principal)]
InstructorDep = Annotated[Principal, Depends(require_instructor)]
