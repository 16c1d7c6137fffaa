"""Errors the API answers with: a status code and a JSON body `{"detail": sentence, "field": name | null}`."""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from grader.service.text import shown

log = logging.getLogger("grader.service")


class APIError(Exception):
    """An answer other than success; `detail` says what is wrong, `field` which input (when one is to blame)."""

    def __init__(self, status_code: int, detail: str, *, field: str | None = None,
                 headers: dict[str, str] | None = None) -> None:
        super().__init__(detail)
        self.status_code = status_code
        self.detail = detail
        self.field = field
        self.headers = headers


def not_found(what: str) -> APIError:
    return APIError(404, what)


def install_handlers(app: FastAPI) -> None:
    @app.exception_handler(APIError)
    async def _api_error(_request: Request, exc: APIError) -> JSONResponse:
        return JSONResponse({"detail": exc.detail, "field": exc.field}, status_code=exc.status_code,
                            headers=exc.headers)

    @app.exception_handler(RequestValidationError)
    async def _invalid_request(_request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [{"loc": [shown(p) if isinstance(p, str) else p for p in e.get("loc", ())],
                   "msg": shown(e.get("msg", ""), 300), "type": e.get("type")} for e in exc.errors()]
        first = errors[0] if errors else {"loc": [], "msg": "invalid request"}
        if first.get("type") == "json_invalid":  # malformed, not invalid: a 400, as POST /api/submissions
            reason = (exc.errors()[0].get("ctx") or {}).get("error", "")
            return JSONResponse({"detail": shown(f"the body is not valid JSON: {reason}", 300), "field": None},
                                status_code=400)
        field = ".".join(str(p) for p in first["loc"][1:]) or None  # loc[0] is body / query / path
        where = f"{first['loc'][0]} " if first["loc"] else ""
        detail = f"{where}{field}: {first['msg']}" if field else first["msg"]
        return JSONResponse({"detail": detail, "field": field, "errors": errors}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(_request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return JSONResponse({"detail": shown(exc.detail, 300), "field": None}, status_code=exc.status_code,
                            headers=getattr(exc, "headers", None))

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:  # a bug: logged, never a traceback
        log.exception("internal error answering %s %s", request.method, request.url.path)
        return JSONResponse({"detail": "internal server error", "field": None}, status_code=500)
