"""The monitor's web server (aiohttp): the page, a server-sent event stream, the e-stop.

    GET  /         the page (static/index.html, static/monitor.js)
    GET  /events   text/event-stream: a LiveView snapshot as JSON every `period` seconds
    POST /estop    body {"action": "engage" | "release"}: an e-stop Control on the bus

Each browser gets its own stream coroutine; one that reads slowly only delays its own
snapshots (aiohttp waits on that socket alone), never the bus callbacks or other browsers.
"""

from __future__ import annotations

import asyncio
import json
import logging
from collections.abc import Callable
from pathlib import Path

from aiohttp import web

from antcar_lab.monitor.live import LiveView

STATIC = Path(__file__).parent / "static"
ESTOP_ACTIONS = ("engage", "release")

log = logging.getLogger("antcar_lab.monitor")


def make_app(view: LiveView, robot: str, send_estop: Callable[[str], None],
             period: float = 0.25) -> web.Application:
    async def index(_request: web.Request) -> web.FileResponse:
        return web.FileResponse(STATIC / "index.html")

    async def events(request: web.Request) -> web.StreamResponse:
        response = web.StreamResponse(headers={"Content-Type": "text/event-stream",
                                               "Cache-Control": "no-cache"})
        await response.prepare(request)
        try:
            while True:
                body = json.dumps(view.snapshot(robot), separators=(",", ":"))
                await response.write(f"data: {body}\n\n".encode())
                await asyncio.sleep(period)
        except (ConnectionResetError, asyncio.CancelledError):
            pass  # the browser went away
        return response

    async def estop(request: web.Request) -> web.Response:
        try:
            action = (await request.json()).get("action")
        except (json.JSONDecodeError, AttributeError):
            action = None
        if action not in ESTOP_ACTIONS:
            return web.json_response(
                {"error": 'the body must be {"action": "engage"} or {"action": "release"}'},
                status=400)
        send_estop(action)
        log.warning("e-stop %s sent from the monitor (%s)", action, request.remote)
        return web.json_response({"sent": action})

    app = web.Application()
    app.router.add_get("/", index)
    app.router.add_get("/events", events)
    app.router.add_post("/estop", estop)
    app.router.add_static("/static", STATIC)
    return app
