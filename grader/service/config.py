"""Service settings, typed and read from `GRADER_*` environment variables (documented in docs/service.md)."""

from __future__ import annotations

import os
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, SecretStr, ValidationError, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from grader.core.errors import InputError

#: File in the data folder holding the instructor token generated at first start (mode 0600).
INSTRUCTOR_TOKEN_FILE = "instructor_token"


class Settings(BaseSettings):
    """Everything the service can be told; each field is `GRADER_<NAME>` in the environment."""

    model_config = SettingsConfigDict(env_prefix="GRADER_", extra="ignore", frozen=True)

    data_dir: Path = Field(Path("data"), description="folder for the SQLite database, image files and the "
                                                     "generated instructor token (relative to the working folder)")
    database_url: str | None = Field(None, description="SQLAlchemy URL, e.g. postgresql+psycopg://user@host/db; "
                                                       "default: a SQLite file grader.db in the data folder")
    host: str = Field("127.0.0.1", description="interface `grader serve` listens on (--host overrides)")
    port: int = Field(8000, ge=1, le=65535, description="TCP port `grader serve` listens on (--port overrides)")
    workers: int = Field(2, ge=1, le=64, description="sandboxed grading workers (processes), one submission each")
    timeout_s: float = Field(60.0, gt=0, le=3600, description="seconds one submission's program may take: its "
                                                            "compile, link and draws on every scene (the grader's "
                                                            "own work is not counted)")
    grader_timeout_s: float = Field(300.0, gt=0, le=3600, description="seconds the grader's own work may take per "
                                                                      "submission (references, diagnosis, images): "
                                                                      "from half of it on no diagnosis is started; "
                                                                      "the scores are still given")
    worker_memory_mb: int = Field(4096, ge=256, description="memory limit (RLIMIT_DATA) of each worker, MiB")
    max_source_bytes: int = Field(64 * 1024, ge=1024, le=64 * 1024,
                                  description="size limit of each shader source, bytes (the engine's limit "
                                              "is 64 KiB)")
    body_timeout_s: float = Field(30.0, gt=0, le=3600, description="seconds a request body may stall (nothing "
                                                                  "received) before the request is answered 408")
    max_pending_per_student: int = Field(3, ge=1, description="queued + running submissions a student may have")
    submissions_per_minute: int = Field(10, ge=1, description="submissions a student may post per minute")
    max_attempts: int = Field(3, ge=1, description="times a submission is started before it is given up as "
                                                   "crashed (each server stop mid-grading costs one)")
    assignments_dir: Path | None = Field(None, description="folder of assignment files (*.toml) the service "
                                                           "offers instead of the built-in ones")
    course_dir: Path | None = Field(None, description="the instructor's course folder: assignments/*.toml and "
                                                      "profiles/*.toml offered besides the built-in ones "
                                                      "(`grader serve --course` overrides)")
    diagnose: bool = Field(True, description="name the known mistake that explains an imperfect scene")
    match_model: bool = Field(True, description="report which reference lighting model the images match best")
    broker_url: str | None = Field(None, description="scale-out mode: the Celery broker (redis://host:6379/0); "
                                                     "the API only queues, `grader worker` processes grade "
                                                     "(docs/scaling.md). Unset: the server grades itself")
    image_store: Literal["local", "database"] = Field("local", description="where per-scene PNGs go: `local` "
                                                                            "(the data folder) or `database` "
                                                                            "(a table: no shared disk needed)")
    lease_s: float = Field(30.0, ge=1, le=3600, description="seconds a claim holds without renewal (renewed every "
                                                            "third of it while grading); an expired one is "
                                                            "queued again")
    sweep_s: float = Field(5.0, gt=0, le=600, description="scale-out: seconds between the sweeper's rounds "
                                                          "(expired leases, unpublished submissions)")
    publish_grace_s: float = Field(10.0, gt=0, le=3600, description="scale-out: seconds after its commit a "
                                                                    "submission never published is published "
                                                                    "by the sweeper")
    log_format: Literal["text", "json"] = Field("text", description="`json`: one JSON object per log line, with "
                                                                    "`submission_id` where there is one")
    cache_dir: str | None = Field(None, description="folder of the persistent render cache the workers share "
                                                    "(reference and mistake-variant images; `grader warm` "
                                                    "fills it), or `off`; default: render-cache in the data "
                                                    "folder")
    cache_max_mb: int = Field(2048, ge=1, description="size bound of the render cache, MiB (the least recently "
                                                      "used entries are removed first)")
    instructor_token: SecretStr | None = Field(None, description="the instructor's bearer token; if unset, one "
                                                                 "is generated at first start and stored in "
                                                                 "the data folder")

    @field_validator("broker_url")
    @classmethod
    def _redis_broker(cls, value: str | None) -> str | None:
        if value and not value.startswith(("redis://", "rediss://", "redis+socket://")):
            raise ValueError("the broker must be Redis: redis://[:password@]host:6379/0 (or rediss:// for TLS)")
        return value or None

    @property
    def resolved_data_dir(self) -> Path:
        return self.data_dir.expanduser().resolve()

    @property
    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{self.resolved_data_dir / 'grader.db'}"

    @property
    def scale_out(self) -> bool:
        return bool(self.broker_url)

    @property
    def images_dir(self) -> Path:
        return self.resolved_data_dir / "images"

    @property
    def render_cache_dir(self) -> Path | None:
        """The render cache's folder (None: `off`)."""
        from grader.engine.framestore import parse_cache_dir

        return parse_cache_dir(self.cache_dir, self.resolved_data_dir / "render-cache")

    def render_cache_env(self) -> dict[str, str]:
        """The environment that gives sandboxed workers this render cache (grader.engine.framestore reads it when
        a worker starts): set it before the worker pool starts."""
        from grader.engine.framestore import ENV_DIR, ENV_MAX_MB, OFF

        folder = self.render_cache_dir
        return {ENV_DIR: OFF if folder is None else str(folder), ENV_MAX_MB: str(self.cache_max_mb)}


def load_settings(**overrides: Any) -> Settings:
    """Settings from the environment (plus overrides); a bad value is an InputError naming the variable."""
    try:
        return Settings(**overrides)
    except ValidationError as err:
        first = err.errors()[0]
        name = "GRADER_" + "_".join(str(p) for p in first["loc"]).upper()
        raise InputError(f"{first['msg']} (got {first.get('input')!r})", field=name) from None


@dataclass(frozen=True)
class InstructorToken:
    value: str
    source: str  # "GRADER_INSTRUCTOR_TOKEN" or the path of the file it is stored in
    generated: bool = False


def instructor_token(settings: Settings) -> InstructorToken:
    """The instructor token: from the environment, else the data folder's file, else a new one written there."""
    if settings.instructor_token is not None and settings.instructor_token.get_secret_value():
        return InstructorToken(settings.instructor_token.get_secret_value(), "GRADER_INSTRUCTOR_TOKEN")
    path = settings.resolved_data_dir / INSTRUCTOR_TOKEN_FILE
    try:
        value = path.read_text().strip()
    except FileNotFoundError:
        pass
    else:
        if not value:
            raise InputError("the instructor token file is empty: delete it to have a new token generated, or "
                             "set GRADER_INSTRUCTOR_TOKEN", file=str(path))
        return InstructorToken(value, str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    value = secrets.token_urlsafe(32)
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(value + "\n")
    try:
        os.link(tmp, path)  # atomic and never overwrites a token another process just wrote
    except FileExistsError:
        return instructor_token(settings)
    finally:
        tmp.unlink()
    return InstructorToken(value, str(path), generated=True)
