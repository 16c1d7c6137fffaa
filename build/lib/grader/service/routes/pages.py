"""The web page students and the instructor use: one HTML page (`/`) and its script and style sheet
(`/static/...`), plain files from grader/service/static/ with no build step.

The page talks to the API with the token the user enters (kept in the browser's localStorage); images need
that token too, so the script fetches them and shows them as blob URLs. Only the files that are in the static
folder when the app starts are served (a fixed table, no path from the request reaches the file system).
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse

from grader.service.errors import APIError

router = APIRouter(include_in_schema=False)

STATIC_DIR = Path(__file__).resolve().parent.parent / "static"
_MEDIA_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                ".css": "text/css; charset=utf-8", ".svg": "image/svg+xml", ".png": "image/png",
                ".ico": "image/x-icon"}
#: The page's files are small and change with the server's version: revalidate every time (ETag).
_HEADERS = {"Cache-Control": "no-cache", "X-Content-Type-Options": "nosniff"}
_PAGE_HEADERS = {**_HEADERS, "Content-Security-Policy": "default-src 'self'; img-src 'self' blob: data:; "
                                                        "object-src 'none'; base-uri 'none'; frame-ancestors 'none'",
                 "Referrer-Policy": "no-referrer"}


def _static_files() -> dict[str, Path]:
    if not STATIC_DIR.is_dir():
        return {}
    return {p.name: p for p in sorted(STATIC_DIR.iterdir())
            if p.is_file() and p.suffix in _MEDIA_TYPES and not p.name.startswith(".")}


_FILES = _static_files()


@router.api_route("/", methods=["GET", "HEAD"])
def index() -> FileResponse:
    """The page."""
    return FileResponse(STATIC_DIR / "index.html", media_type=_MEDIA_TYPES[".html"], headers=_PAGE_HEADERS)


@router.api_route("/static/{name}", methods=["GET", "HEAD"])
def static_file(name: str) -> FileResponse:
    """One of the page's files (script, style sheet, icon)."""
    path = _FILES.get(name)
    if path is None:
        raise APIError(404, "no such file")
    return FileResponse(path, media_type=_MEDIA_TYPES[path.suffix], headers=_HEADERS)
