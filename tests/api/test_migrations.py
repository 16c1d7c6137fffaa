"""Schema migrations (grader.service.migrate): a database of release 0.1.0 (create_all, no alembic_version) is
taken over by `grader serve` without losing a submission; the migrations make what create_all made and their
head matches the models; a newer or foreign database is refused with exit code 2; an added revision upgrades an
old database, which `grader students` refuses. On SQLite and on PostgreSQL."""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import uuid
from datetime import UTC, datetime
from pathlib import Path

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from PIL import Image
from sqlalchemy import inspect, select, text

from grader.core.errors import DatabaseSchemaError
from grader.service.db import Database
from grader.service.migrate import (
    BASELINE,
    LEGACY_COLUMNS,
    MIGRATIONS,
    VERSION_TABLE,
    alembic_config,
    head_revision,
    migration_transaction,
    prepare_database,
)
from grader.service.models import Base, ImageFile, Result, Student, Submission
from grader.service.security import hash_token
from grader.service.storage import ImageStore

from ._server import GRADER, REPO, Server, free_port

TOKEN = "student-token-of-release-0.1"


@pytest.fixture(params=["sqlite", "postgresql"])
def url(request, tmp_path):
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'data' / 'grader.db'}"
    return request.getfixturevalue("postgres").fresh_database(f"m_{uuid.uuid4().hex[:12]}")


def _grader(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    base = {k: v for k, v in os.environ.items() if not k.startswith("GRADER_")}
    return subprocess.run([str(GRADER), *args], env=base | env, capture_output=True, text=True, timeout=120,
                          cwd=REPO)


def _revisions(url: str) -> tuple[str, ...]:
    db = Database(url)
    try:
        with db.engine.connect() as connection:
            return MigrationContext.configure(connection).get_current_heads()
    finally:
        db.dispose()


def _release_0_1_database(url: str, data_dir: Path) -> str:
    """What release 0.1.0 leaves behind: tables from create_all, a student, a graded submission with its result
    and a stored image. The submission's id."""
    db = Database(url)
    with migration_transaction(db) as connection:  # what 0.1.0's create_all made (test_legacy_columns_...)
        command.upgrade(alembic_config(connection), BASELINE)
        connection.execute(text(f"DROP TABLE {VERSION_TABLE}"))
    png = io.BytesIO()
    Image.new("RGB", (4, 4), (200, 30, 30)).save(png, "PNG")
    sid = uuid.uuid4().hex
    stored = ImageStore(data_dir).write(sid, 1, {"front": {"student": png.getvalue()}})
    finished = datetime(2026, 11, 2, 10, 30, tzinfo=UTC)
    with db.write() as s:
        s.execute(text("INSERT INTO students (name, token_hash, created_at) VALUES (:n, :t, :c)"),
                  {"n": "Ada Old-Release", "t": hash_token(TOKEN), "c": finished.replace(tzinfo=None)})
        student_id = s.scalar(text("SELECT id FROM students"))
        s.execute(Submission.__table__.insert().values(  # the columns of 0.1.0 only (the model has more now)
            id=sid, student_id=student_id, assignment="ambient", profile="pv227",
            vertex_source="#version 330 core\nvoid main() {}\n", fragment_source="// frag\n",
            vertex_name="vertex.glsl", fragment_name="fragment.glsl", status="graded", score=87.5,
            attempts=1, claimed_by="old-host:1", created_at=finished, claimed_at=finished, finished_at=finished))
        s.add(Result(submission_id=sid, attempt=1, data={
            "status": "graded", "assignment": "ambient", "profile": "pv227", "score": 87.5, "message": "graded",
            "compile": {"ok": True, "errors": [], "warnings": []}, "matched_model": "ambient",
            "scenes": [{"name": "front", "score": 87.5, "weight": 1.0, "visibility": "visible",
                        "metrics": {"rmse": 0.01}, "diagnosis": None, "notes": [],
                        "images": {"student": stored[0].result_path}}]}))
        s.add(ImageFile(submission_id=sid, scene="front", kind="student", path=stored[0].path,
                        size_bytes=stored[0].size_bytes))
    with db.engine.connect() as connection:
        assert VERSION_TABLE not in inspect(connection).get_table_names()
    db.dispose()
    return sid


def test_serve_takes_over_a_release_0_1_database_without_losing_a_submission(url, tmp_path):
    data = tmp_path / "data"
    sid = _release_0_1_database(url, data)
    database_url = None if url.startswith("sqlite") else url  # SQLite: the default file in the data folder
    with Server(data, database_url=database_url, GRADER_WORKERS="1") as server:
        assert f"upgraded from release 0.1.0's schema to revision {head_revision()}" in server.output(tail=None)
        student = server.client(TOKEN)
        assert student.get("/api/me").json()["name"] == "Ada Old-Release"
        detail = student.get(f"/api/submissions/{sid}").json()
        assert (detail["status"], detail["score"], detail["attempts"]) == ("graded", 87.5, 1)
        assert detail["finished_at"].startswith("2026-11-02T10:30:00")
        assert detail["result"]["scenes"][0]["metrics"] == {"rmse": 0.01}
        image = student.get(f"/api/submissions/{sid}/scenes/front/student.png")
        assert image.status_code == 200 and image.content.startswith(b"\x89PNG")
    assert _revisions(url) == (head_revision(),)


def _same_sql(sql: str | None) -> tuple[str, ...] | None:
    """A CREATE statement up to what a batch migration's table copy changes and nothing else means: SQLite's
    rename quotes the table's name, and the constraints come back in another order."""
    if sql is None:
        return None
    flat = " ".join(sql.replace('"', "").split())  # ALTER TABLE ADD COLUMN appends to the last line
    head, _, body = flat.partition("(")
    return (head.strip(), *sorted(part.strip() for part in body.strip().removesuffix(")").split(",")))


def _schema(url: str) -> dict:
    """Everything the database says about grader's tables."""
    db = Database(url)
    try:
        with db.engine.connect() as connection:
            inspector = inspect(connection)
            schema = {}
            for table in sorted(set(inspector.get_table_names()) - {VERSION_TABLE}):
                schema[table] = {
                    "columns": [(c["name"], str(c["type"]), c["nullable"], c.get("default"))
                                for c in inspector.get_columns(table)],
                    "primary key": inspector.get_pk_constraint(table),
                    "foreign keys": sorted(str(fk) for fk in inspector.get_foreign_keys(table)),
                    "indexes": sorted(str(ix) for ix in inspector.get_indexes(table)),
                    "unique": sorted(str(uq) for uq in inspector.get_unique_constraints(table)),
                }
            if db.dialect == "sqlite":  # the CREATE statements themselves
                schema["sql"] = sorted((name, _same_sql(sql)) for name, sql in connection.exec_driver_sql(
                    "SELECT name, sql FROM sqlite_master WHERE name != 'alembic_version' "
                    "AND name NOT LIKE 'sqlite_%'").all())
            return schema
    finally:
        db.dispose()


def test_migrations_make_what_create_all_made(request, tmp_path):
    for dialect in ("sqlite", "postgresql"):
        if dialect == "sqlite":
            made, migrated = (f"sqlite:///{tmp_path / name}.db" for name in ("made", "migrated"))
        else:
            cluster = request.getfixturevalue("postgres")
            made, migrated = (cluster.fresh_database(f"{name}_{uuid.uuid4().hex[:8]}")
                              for name in ("made", "migrated"))
        db = Database(made)
        db.create_all()
        db.dispose()
        db = Database(migrated)
        assert prepare_database(db).action == "created"
        db.dispose()
        assert _schema(migrated) == _schema(made), dialect
        assert set(_schema(migrated)) >= set(LEGACY_COLUMNS)


def test_head_matches_the_models(url):
    """A model change without its migration fails here (write one: docs/service.md, "Schema migrations")."""
    db = Database(url)
    try:
        prepare_database(db)
        with db.engine.connect() as connection:
            context = MigrationContext.configure(connection, opts={"compare_type": True})
            assert compare_metadata(context, Base.metadata) == []
    finally:
        db.dispose()


def test_legacy_columns_are_the_baseline_revision(tmp_path):
    db = Database(f"sqlite:///{tmp_path / 'baseline.db'}")
    try:
        with migration_transaction(db) as connection:
            command.upgrade(alembic_config(connection), BASELINE)
        with db.engine.connect() as connection:
            inspector = inspect(connection)
            tables = set(inspector.get_table_names()) - {VERSION_TABLE}
            assert {t: frozenset(c["name"] for c in inspector.get_columns(t)) for t in tables} == LEGACY_COLUMNS
    finally:
        db.dispose()


def test_a_database_of_a_newer_release_is_refused_with_exit_code_2(url, tmp_path):
    db = Database(url)
    prepare_database(db)
    with db.write() as s:
        s.execute(text(f"UPDATE {VERSION_TABLE} SET version_num = '0999_future'"))
    db.dispose()
    env = {"GRADER_DATA_DIR": str(tmp_path / "data"), "GRADER_DATABASE_URL": url}
    commands = [("serve", "--port", "1"), ("students", "list")][:2 if url.startswith("sqlite") else 1]
    for args in commands:
        done = _grader(*args, env=env)
        assert done.returncode == 2, (args, done.stdout, done.stderr)
        assert "schema revision 0999_future" in done.stderr and "newer grader" in done.stderr, done.stderr
        assert "Traceback" not in done.stderr
    assert _revisions(url) == ("0999_future",)  # untouched


def test_a_database_that_cannot_be_reached_is_refused_with_exit_code_2(tmp_path):
    url = f"postgresql+psycopg://grader@127.0.0.1:{free_port()}/nowhere"  # nothing listens there
    done = _grader("students", "list", env={"GRADER_DATA_DIR": str(tmp_path / "data"), "GRADER_DATABASE_URL": url})
    assert done.returncode == 2 and "cannot open the database postgresql+psycopg://grader@127.0.0.1" in done.stderr
    assert "Traceback" not in done.stderr


def test_a_database_that_is_not_graders_is_refused(url, tmp_path):
    db = Database(url)
    with db.write() as s:
        s.execute(text("CREATE TABLE invoices (id INTEGER PRIMARY KEY, total INTEGER)"))
    done = _grader("serve", env={"GRADER_DATA_DIR": str(tmp_path / "data"), "GRADER_DATABASE_URL": url})
    assert done.returncode == 2 and "not a grader database" in done.stderr and "invoices" in done.stderr
    Base.metadata.create_all(db.engine)  # grader's tables now, but one of them changed by hand
    with db.write() as s:
        s.execute(text("ALTER TABLE results ADD COLUMN reviewer VARCHAR(20)"))
    with pytest.raises(DatabaseSchemaError, match="table results has unknown columns reviewer"):
        prepare_database(db)
    with db.engine.connect() as connection:
        assert VERSION_TABLE not in inspect(connection).get_table_names()  # not stamped
    db.dispose()


#: A next revision, as a maintainer would add one: a new nullable column, in a batch block (SQLite copies the
#: table, PostgreSQL alters it). Its id is far from the real ones (so it never collides with the next release's).
NEXT = "0900"
SECOND_REVISION = f'''
import sqlalchemy as sa
from alembic import op

revision = "{NEXT}"
down_revision = "{head_revision()}"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("submissions") as batch_op:
        batch_op.add_column(sa.Column("note", sa.String(200), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("submissions") as batch_op:
        batch_op.drop_column("note")
'''


def test_an_added_revision_upgrades_an_old_database_and_students_commands_wait_for_serve(url, tmp_path):
    migrations = tmp_path / "migrations"
    shutil.copytree(MIGRATIONS, migrations, ignore=shutil.ignore_patterns("__pycache__"))
    (migrations / "versions" / f"{NEXT}_note.py").write_text(SECOND_REVISION)
    sid = _release_0_1_database(url, tmp_path / "data")
    db = Database(url)
    try:
        with pytest.raises(DatabaseSchemaError, match="made by release 0.1.0, older than this release's revision "
                                                      f"{NEXT}: start `grader serve`"):
            prepare_database(db, upgrade_existing=False, migrations=migrations)
        assert _revisions(url) == ()  # refused: nothing written
        state = prepare_database(db, migrations=migrations)
        assert (state.before, state.after, state.action) == (BASELINE, NEXT, "stamped")
        assert f"upgraded from release 0.1.0's schema to revision {NEXT}" in state.describe()
        assert _revisions(url) == (NEXT,)
        with db.session() as s:
            row = s.execute(text("SELECT status, score, note FROM submissions WHERE id = :id"), {"id": sid}).one()
            assert tuple(row) == ("graded", 87.5, None)
            assert s.scalar(select(Result.data).where(Result.submission_id == sid))["score"] == 87.5
            assert s.scalar(select(Student.name)) == "Ada Old-Release"
            assert s.scalar(select(ImageFile.path).where(ImageFile.submission_id == sid)).endswith("student.png")
        assert prepare_database(db, migrations=migrations).action == "current"
        # this release now meets a database of the "next" one
        with pytest.raises(DatabaseSchemaError, match=f"schema revision {NEXT}, which this release"):
            prepare_database(db)
        with migration_transaction(db) as connection:  # back to 0001: the students' way refuses, the server's works
            command.downgrade(alembic_config(connection, migrations), BASELINE)
        with pytest.raises(DatabaseSchemaError, match=f"at schema revision {BASELINE}, older"):
            prepare_database(db, upgrade_existing=False, migrations=migrations)
        state = prepare_database(db, migrations=migrations)
        assert (state.before, state.action) == (BASELINE, "upgraded")
    finally:
        db.dispose()


def test_revision_0002_keeps_every_student_active_with_their_token_and_goes_back(url, tmp_path):
    """0001 -> 0002 on a database with data: the student keeps their token and is active; the roster id is
    unique, a revoked token is NULL (any number of them); going back to 0001 keeps the rows."""
    from sqlalchemy.exc import IntegrityError

    sid = _release_0_1_database(url, tmp_path / "data")
    db = Database(url)
    try:
        state = prepare_database(db)
        assert (state.before, state.action) == (BASELINE, "stamped") and state.after >= "0002"
        with db.session() as s:
            ada = s.scalar(select(Student))
            assert (ada.name, ada.token_hash, ada.active, ada.external_id, ada.email) == (
                "Ada Old-Release", hash_token(TOKEN), True, None, None)
            assert s.scalar(select(Submission.score).where(Submission.id == sid)) == 87.5
        with db.write() as s:
            s.add_all([Student(name="Bo", token_hash=None, external_id="x1", email="bo@example.org"),
                       Student(name="Cy", token_hash=None, external_id=None)])
        with pytest.raises(IntegrityError), db.write() as s:
            s.add(Student(name="Di", token_hash=hash_token("d"), external_id="x1"))
        with migration_transaction(db) as connection:
            command.downgrade(alembic_config(connection), BASELINE)
        with db.engine.connect() as connection:
            rows = connection.execute(text("SELECT name, token_hash FROM students ORDER BY name")).all()
            columns = {c["name"] for c in inspect(connection).get_columns("students")}
        assert columns == LEGACY_COLUMNS["students"]
        assert [r[0] for r in rows] == ["Ada Old-Release", "Bo", "Cy"]
        assert rows[0][1] == hash_token(TOKEN) and all(r[1].startswith("revoked-") for r in rows[1:])
        assert prepare_database(db).action == "upgraded"
    finally:
        db.dispose()
