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


def test_no_docs_pages_that_load_scripts_from_a_cdn(server):
    """/docs and /redoc would run a CDN's unpinned scripts on the origin that keeps the tokens: not served."""
    for path in ("/docs", "/redoc", "/docs/oauth2-redirect"):
        assert server.client().get(path).status_code == 404, path
    assert "/openapi.json" in server.client().get("/").text
    for path in ("/", "/openapi.json"):
        assert "cdn" not in server.client().get(path).text.lower()
