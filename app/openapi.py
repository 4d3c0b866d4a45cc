"""The OpenAPI schema says what the routes really answer, and ``/docs`` is served from our own files.

Every route declares, besides its own answers (404, 409 and the like, at its decorator with
``answers(...)``), the ones that come from what runs before it, derived here so that no route
can forget them: the guards of ``app.security`` (400 for a foreign Host, 413 for a body over the
limit, 403 for a cross-origin request that is not GET / HEAD / OPTIONS) and the sign-in check of
``app.auth`` (401, 429, and 403 where the route's least role is above viewer), read from the
route's dependencies (``require_<role>``, ``page_<role>``). The pages answer those with the
sign-in form (HTML), the API with ``{"detail": str}`` (``ErrorPublic``). A 422 is always FastAPI's
``HTTPValidationError`` shape; routes that refuse a value themselves raise ``invalid(...)``.

``/docs``: FastAPI's Swagger page loads its script and style from a CDN; here it loads the copies
under ``frontend_assets/vendor/swagger-ui/`` and carries a Content-Security-Policy (its one inline
script by hash). The ReDoc page (CDN only) is off.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.openapi.utils import get_openapi
from fastapi.responses import HTMLResponse
from fastapi.routing import APIRoute, iter_route_contexts
from pydantic import BaseModel

from app import security

SWAGGER = "/static/vendor/swagger-ui"
DESCRIPTIONS = {
    400: "the Host header names another server (DNS-rebinding guard)",
    401: "sign-in needed: no token, or an unknown or revoked one",
    403: "the user's role is below the route's, or the request comes from another origin",
    404: "no such run or episode",
    409: "the episode is still being flown, or the client_id names another label",
    413: f"request body larger than {security.MAX_BODY_BYTES} bytes",
    429: "too many failed sign-ins from this address (Retry-After says when to try again)",
}


class ErrorPublic(BaseModel):
    """Every refusal but a 422: FastAPI's ``HTTPException`` body."""

    detail: str


def answers(*codes: int, **descriptions: str) -> dict[int | str, dict[str, Any]]:
    """``responses=`` of a route that gives these error answers itself (``description_404="..."``
    overrides a description)."""
    return {code: {"model": ErrorPublic, "description": descriptions.get(f"description_{code}", DESCRIPTIONS[code])}
            for code in codes}  # fmt: skip


def invalid(loc: tuple[str | int, ...], msg: str, value: Any = None) -> RequestValidationError:
    """A 422 in the declared shape (``{"detail": [{"loc", "msg", "type", "input"}]}``) for a value a
    route refuses itself (a range that depends on the stored episode, a command the sim refuses)."""
    return RequestValidationError([{"type": "value_error", "loc": loc, "msg": msg, "input": value}])


def least_role(route: Any) -> tuple[str, bool] | None:
    """``(role, is_page)`` of the route's sign-in dependency (an ``APIRoute`` or FastAPI's
    ``RouteContext`` of one, with its router's dependencies); None for a public route."""
    stack = [route.dependant]
    while stack:
        dep = stack.pop()
        name = getattr(dep.call, "__name__", "")
        for prefix, page in (("require_", False), ("page_", True)):
            if name.startswith(prefix):
                return name[len(prefix):], page
        stack.extend(dep.dependencies)
    return None


def guard_answers(route: Any, method: str) -> dict[int, bool]:
    """The answers that come from before the route (``{code: as_html}``): the guards', sign-in's."""
    codes = {400: False, 413: False}
    if method not in security.SAFE_METHODS:
        codes[403] = False
    role = least_role(route)
    if role is not None:
        name, page = role
        codes.update({401: page, 429: False})
        if name != "viewer":
            codes[403] = page
    return codes


def _response(code: int, html: bool) -> dict[str, Any]:
    if html:
        return {"description": DESCRIPTIONS[code] + " (the sign-in page)", "content": {"text/html": {}}}
    return {"description": DESCRIPTIONS[code],
            "content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorPublic"}}}}  # fmt: skip


def schema_with_answers(app: FastAPI) -> dict[str, Any]:
    """The app's OpenAPI schema with every route's guard and sign-in answers declared (cached)."""
    if app.openapi_schema is None:
        schema = get_openapi(title=app.title, version=app.version, routes=app.routes)
        schema.setdefault("components", {}).setdefault("schemas", {})["ErrorPublic"] = ErrorPublic.model_json_schema()
        for route in iter_route_contexts(app.routes):  # included routers' routes with their prefixes and deps
            if not isinstance(route.original_route, APIRoute) or not route.include_in_schema:
                continue
            for method in route.methods:
                op = schema["paths"][route.path_format][method.lower()]
                responses = op["responses"]
                for code, html in guard_answers(route, method).items():
                    responses.setdefault(str(code), _response(code, html))
                if _takes_any_input(op):
                    responses.pop("422", None)  # FastAPI declares it for any parameter; none is refused
        app.openapi_schema = schema
    return app.openapi_schema


def _takes_any_input(op: dict[str, Any]) -> bool:
    """True when no request can fail the operation's validation: no body, and only plain string
    parameters without constraints (the 3D view's file path)."""
    keys = {"type", "title"}
    return "requestBody" not in op and all(set(p.get("schema", {})) <= keys and p["schema"].get("type") == "string"
                                           for p in op.get("parameters", []))


def install(app: FastAPI) -> None:
    """The schema with the answers, and ``/docs`` from the vendored Swagger UI (create the app with
    ``docs_url=None, redoc_url=None``)."""
    app.openapi = lambda: schema_with_answers(app)

    async def docs(request: Request) -> HTMLResponse:  # a plain route, as FastAPI's own /docs
        page = get_swagger_ui_html(openapi_url=app.openapi_url, title=f"{app.title} — API",
                                   swagger_js_url=f"{SWAGGER}/swagger-ui-bundle.js",
                                   swagger_css_url=f"{SWAGGER}/swagger-ui.css",
                                   swagger_favicon_url=f"{SWAGGER}/favicon-32x32.png")  # fmt: skip
        html = page.body.decode()
        return HTMLResponse(html, headers={"Content-Security-Policy": security.page_csp(html, None)})

    app.add_route("/docs", docs, include_in_schema=False)
