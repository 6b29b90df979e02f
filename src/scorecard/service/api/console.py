"""The curator console: static pages under /ui, shipped as package data, no build step.

The pages hold no secret and need no session: the browser keeps the API key in the tab's
sessionStorage and sends it as a header to the same /v1 routes the SDK uses, so the server's
role checks apply unchanged. Every console response carries a Content-Security-Policy that
allows scripts and styles from this origin only (no inline script, no eval), so a string from
an entry can never run even if some code path mistook it for markup.
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException
from fastapi.responses import RedirectResponse, Response

CONSOLE_PATH = "/ui"
_FILES = {"index.html": "text/html; charset=utf-8", "console.js": "text/javascript; charset=utf-8",
          "console.css": "text/css; charset=utf-8"}  # fmt: skip
CONTENT_SECURITY_POLICY = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
    "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
)
SECURITY_HEADERS = {
    "Content-Security-Policy": CONTENT_SECURITY_POLICY,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "X-Frame-Options": "DENY",
    "Cache-Control": "no-cache",
}

router = APIRouter(include_in_schema=False)


def _read(name: str) -> bytes:
    from importlib.resources import files  # on first use: the service's start-up need not pay for it

    return files("scorecard.service").joinpath("console", name).read_bytes()


@router.get(CONSOLE_PATH)
async def console_root() -> Response:
    return RedirectResponse(f"{CONSOLE_PATH}/", status_code=308, headers=SECURITY_HEADERS)


@router.get(CONSOLE_PATH + "/{name}")
@router.get(CONSOLE_PATH + "/", name="console_index")
async def console_file(name: str = "index.html") -> Response:
    if name not in _FILES:
        raise HTTPException(404, f"no console file {name!r}")
    return Response(_read(name), media_type=_FILES[name], headers=SECURITY_HEADERS)
