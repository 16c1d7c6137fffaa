"""The web page (a placeholder until the student page lands)."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

router = APIRouter(include_in_schema=False)

_PLACEHOLDER = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>shader-grader</title></head>
<body><h1>shader-grader</h1>
<p>The grading service is running. The API is described at <a href="/docs">/docs</a>
(<a href="/openapi.json">openapi.json</a>).</p></body></html>
"""


@router.get("/", response_class=HTMLResponse)
def index() -> str:
    return _PLACEHOLDER
