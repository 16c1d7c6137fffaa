"""GET /healthz."""

from __future__ import annotations


def test_healthz(any_server):
    r = any_server.client().get("/healthz")
    assert r.status_code == 200
    data = r.json()
    assert data["status"] == "ok" and data["workers"] == 2
    assert data["database"] == ("sqlite" if any_server.env.get("GRADER_DATABASE_URL") is None else "postgresql")
    assert data["queued"] >= 0 and data["running"] >= 0


def test_index_page_and_openapi(server):
    assert "shader-grader" in server.client().get("/").text
    paths = server.client().get("/openapi.json").json()["paths"]
    assert {"/api/submissions", "/api/submissions/{submission_id}",
            "/api/submissions/{submission_id}/scenes/{scene}/{image}.png", "/api/assignments",
            "/api/assignments/{name}", "/api/students", "/healthz"} <= set(paths)
