"""Settings from the environment and the instructor token generated at first start."""

from __future__ import annotations

import stat

import pytest

from grader.core.errors import InputError
from grader.service.config import INSTRUCTOR_TOKEN_FILE, instructor_token, load_settings

from ._server import Server, new_student, submit, wait_done


def test_defaults_and_environment(monkeypatch, tmp_path):
    for name in ("GRADER_DATA_DIR", "GRADER_DATABASE_URL", "GRADER_WORKERS", "GRADER_INSTRUCTOR_TOKEN"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.chdir(tmp_path)
    s = load_settings()
    assert s.resolved_data_dir == tmp_path / "data"
    assert s.resolved_database_url == f"sqlite:///{tmp_path / 'data' / 'grader.db'}"
    assert (s.host, s.port, s.workers, s.timeout_s, s.max_source_bytes) == ("127.0.0.1", 8000, 2, 60.0, 65536)
    monkeypatch.setenv("GRADER_DATABASE_URL", "postgresql+psycopg://u@h/db")
    monkeypatch.setenv("GRADER_WORKERS", "3")
    monkeypatch.setenv("GRADER_DIAGNOSE", "false")
    s = load_settings()
    assert s.resolved_database_url == "postgresql+psycopg://u@h/db" and s.workers == 3 and s.diagnose is False
    monkeypatch.setenv("GRADER_MAX_SOURCE_BYTES", "999999")
    with pytest.raises(InputError, match="GRADER_MAX_SOURCE_BYTES"):
        load_settings()


def test_instructor_token_generated_once_and_private(monkeypatch, tmp_path):
    monkeypatch.delenv("GRADER_INSTRUCTOR_TOKEN", raising=False)
    settings = load_settings(data_dir=tmp_path / "data")
    first = instructor_token(settings)
    path = tmp_path / "data" / INSTRUCTOR_TOKEN_FILE
    assert first.generated and first.source == str(path) and len(first.value) >= 40
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    again = instructor_token(settings)
    assert (again.value, again.generated) == (first.value, False)
    from_env = instructor_token(load_settings(data_dir=tmp_path / "data", instructor_token="given"))
    assert (from_env.value, from_env.source) == ("given", "GRADER_INSTRUCTOR_TOKEN")


def test_server_prints_where_the_generated_token_is(tmp_path):
    server = Server(tmp_path / "data", GRADER_WORKERS="1")
    del server.env["GRADER_INSTRUCTOR_TOKEN"]
    with server:
        path = tmp_path / "data" / INSTRUCTOR_TOKEN_FILE
        assert f"instructor token generated and stored in {path}" in server.output(tail=None)
        token = path.read_text().strip()
        assert token not in server.output(tail=None)
        assert server.client(token).get("/api/me").json()["role"] == "instructor"


def test_the_data_folder_is_private(server, unique):
    """The database, its WAL, the images (flip made on demand included) and the folders: the owner's only."""
    student = server.client(new_student(server, unique()))
    detail = wait_done(student, submit(student, "ambient", "correct-pv227"))
    assert student.get(detail["result"]["scenes"][0]["images"]["flip"]).status_code == 200
    paths = [server.data_dir, *server.data_dir.rglob("*")]
    assert any(p.name == "grader.db" for p in paths) and any(p.name == "flip.png" for p in paths)
    loose = [(str(p), oct(stat.S_IMODE(p.stat().st_mode))) for p in paths if p.stat().st_mode & 0o077]
    assert not loose
    assert stat.S_IMODE(server.data_dir.stat().st_mode) == 0o700
