"""``/demo``: a page a person can watch, and the few files it reads.

The page itself is static (``service/demo_page/``: HTML, CSS and JavaScript,
no build step, nothing from another host); it talks to the API like any
client (``GET /v1/models``, the ``/v1/models/{name}/stream`` WebSocket). Besides
its own files it needs two optional folders, served here by name only
(:mod:`service.demo_files`): example sequences (``GNET_DEMO_EXAMPLES``) and
keyframe images (``GNET_DEMO_IMAGES``). ``/`` is a landing page linking it.
"""

from __future__ import annotations

from typing import Annotated

import anyio.to_thread
from fastapi import APIRouter, Depends, Path, Request
from fastapi.responses import FileResponse, HTMLResponse, Response

from service.demo_files import NAME, DemoExamples, DemoFiles
from service.errors import ApiError, responses

router = APIRouter(tags=["demo"])

DemoName = Annotated[
    str, Path(pattern=NAME.pattern, max_length=128, description="e.g. Chopping_14.")
]
KeyframeId = Annotated[int, Path(ge=0, le=999_999, description="The recording's keyframe id.")]

LANDING = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>GNet inference service</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>body{font:16px/1.5 system-ui,sans-serif;max-width:40rem;margin:3rem auto;padding:0 1rem;
color:#1c2430}a{color:#0b57d0}</style></head><body>
<h1>GNet inference service</h1>
<p>Recognition of the current manipulation action and prediction of the next one, from
scene graphs.</p>
<ul>
<li><a href="/demo">Live demo</a>: play a recorded sequence keyframe by keyframe</li>
<li><a href="/docs">API documentation</a> (<a href="/openapi.json">OpenAPI schema</a>)</li>
<li><a href="/v1/models">Served models</a> · <a href="/readyz">readiness</a> ·
<a href="/metrics">metrics</a></li>
</ul></body></html>
"""


async def demo_files(request: Request) -> DemoFiles:
    files: DemoFiles = request.app.state.demo_files
    return files


FilesDep = Annotated[DemoFiles, Depends(demo_files)]


def _asset(files: DemoFiles, name: str, request: Request) -> Response:
    asset = files.asset(name)
    if asset is None:
        raise ApiError(404, "not_found", f"no demo file {name!r}", field="path")
    # no-cache: the browser revalidates (a 304 by ETag), so a new release shows at once.
    headers = {"ETag": asset.etag, "Cache-Control": "no-cache"}
    if request.headers.get("if-none-match") == asset.etag:
        return Response(status_code=304, headers=headers)
    return Response(asset.body, media_type=asset.media_type, headers=headers)


@router.get("/", include_in_schema=False)
async def landing() -> HTMLResponse:
    return HTMLResponse(LANDING)


@router.get("/demo", include_in_schema=False)
async def demo_page(files: FilesDep, request: Request) -> Response:
    return _asset(files, "index.html", request)


@router.get("/demo/static/{asset}", include_in_schema=False)
async def demo_asset(asset: str, files: FilesDep, request: Request) -> Response:
    return _asset(files, asset, request)


@router.get(
    "/demo/examples",
    summary="The example sequences the demo page offers (GNET_DEMO_EXAMPLES)",
)
async def list_examples(files: FilesDep) -> DemoExamples:
    return await anyio.to_thread.run_sync(files.examples)


@router.get(
    "/demo/examples/{name}",
    summary="One example sequence, as `gnet export-demo` wrote it",
    response_class=Response,
    responses={200: {"content": {"application/json": {}}}, **responses(404)},
)
async def get_example(name: DemoName, files: FilesDep) -> Response:
    body = await anyio.to_thread.run_sync(files.example, name)
    if body is None:
        listed = [e.name for e in (await anyio.to_thread.run_sync(files.examples)).examples]
        raise ApiError(404, "not_found", f"no example {name!r}", field="name", allowed=listed[:50])
    return Response(body, media_type="application/json")


@router.get(
    "/demo/images/{demo}/{keyframe_id}.png",
    summary="The recorded image of one keyframe (GNET_DEMO_IMAGES)",
    response_class=FileResponse,
    responses={200: {"content": {"image/png": {}}}, **responses(404)},
)
async def get_image(demo: DemoName, keyframe_id: KeyframeId, files: FilesDep) -> FileResponse:
    path = await anyio.to_thread.run_sync(files.image, demo, keyframe_id)
    if path is None:
        raise ApiError(
            404, "not_found", f"no image of keyframe {keyframe_id} of demo {demo!r}", field="demo"
        )
    return FileResponse(path, media_type="image/png", headers={"Cache-Control": "max-age=3600"})
