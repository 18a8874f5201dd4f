"""``lemsim serve``: the HTTP API, the WebSocket stream and the two pages, over one :class:`Engine`.

HTTP (JSON): ``GET /api/status``, ``POST /api/run`` (``{"rate": "1"|"2"|"10"|"max"}``
optional), ``POST /api/freeze``, ``POST /api/rate``, ``POST /api/reset`` (``{"scenario": name}``
optional), ``POST /api/snapshot`` (``{"name"}`` optional), ``GET /api/snapshots``,
``POST /api/restore`` (``{"name"}``), ``GET /api/malfunctions``, ``POST /api/malfunctions``
(``{"action": "insert"|"remove", "name", "when": {"channel", "op", "value"}}`` — ``when``
arms it), ``GET /api/channels``, ``GET /api/scenarios``, ``GET /api/events?since=N``,
``GET /api/history?channel=NAME&span_s=120`` (the recorded records of the present segment).
Errors are ``{"error": text}`` with a 4xx status.

WebSocket ``/ws``: the client sends ``{"type": "subscribe", "channels": [...], "rate_hz": 10}``
and receives ``{"type": "frame", "seq", "frame", "time_s", "mode", "values": {channel: value}}``
at that rate, every message one telemetry record (one consistent frame), and
``{"type": "event", ...}`` for the event log; ``{"type": "crew", ...}`` moves the crew's controls;
``{"type": "ping"}`` is answered ``pong``. A malformed, oversized, unknown or too frequent message
is answered ``{"type": "error", "error": text}`` and the connection stays open.

Safety: binds 127.0.0.1 unless told otherwise (``lemsim serve --host`` another address needs
``--allow-remote`` and then a token: ``Authorization: Bearer <token>`` or ``?token=`` on
``/api`` and ``/ws``); bodies over ``MAX_HTTP_BODY_BYTES`` are refused (413); each client has a
token bucket of commands (429 / an error message when it is empty).
"""

from __future__ import annotations

import asyncio
import hmac
import json
import math
import time
from importlib import resources
from pathlib import Path

from fastapi import FastAPI, Query, Request, WebSocket, WebSocketDisconnect
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles
from pydantic import TypeAdapter, ValidationError

from lemsim.sim.telemetry import channel_map
from lemsim.station import schemas
from lemsim.station.engine import CommandError, Engine, station_scenarios

STATIC = Path(str(resources.files("lemsim.station") / "static"))
_WS = TypeAdapter(schemas.WsMessage)


class Bucket:
    """Token bucket: ``rate`` per second, ``burst`` at most."""

    def __init__(self, rate: float, burst: float):
        self.rate, self.burst, self.tokens, self.t = rate, burst, burst, time.monotonic()

    def take(self) -> bool:
        now = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (now - self.t) * self.rate)
        self.t = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


def _error(status: int, text: str) -> JSONResponse:
    return JSONResponse({"error": text}, status_code=status)


def _validation_text(exc) -> str:
    errs = exc.errors() if hasattr(exc, "errors") else []
    parts = []
    for e in errs[:5]:
        loc = ".".join(str(x) for x in e.get("loc", ()) if x != "body")
        parts.append(f"{loc or 'message'}: {e.get('msg', 'invalid')}")
    return "; ".join(parts) or "invalid message"


def _clean(v: float):
    return v if math.isfinite(v) else None


class BodyLimit:
    """ASGI middleware: refuse request bodies over ``limit`` bytes (declared or streamed)."""

    def __init__(self, app, limit: int):
        self.app, self.limit = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        declared = dict(scope.get("headers") or []).get(b"content-length")
        if declared is not None and (not declared.isdigit() or int(declared) > self.limit):
            return await _error(413, f"request body over {self.limit} bytes")(scope, receive, send)
        # a streamed (chunked) body is read whole first, up to the limit, so that one over it gets
        # the same 413 as a declared one (raised inside the app, FastAPI's body parser turned it
        # into a 400), then handed to the app in one message
        parts, seen, last = [], 0, None
        while True:
            msg = await receive()
            if msg["type"] != "http.request":
                last = msg                    # the client went away: the app sees it after the body
                break
            seen += len(msg.get("body", b""))
            if seen > self.limit:
                return await _error(413, f"request body over {self.limit} bytes")(scope, receive, send)
            parts.append(msg.get("body", b""))
            if not msg.get("more_body", False):
                break
        queue = [{"type": "http.request", "body": b"".join(parts), "more_body": False}] + ([last] if last else [])

        async def replay():
            return queue.pop(0) if queue else await receive()

        await self.app(scope, replay, send)


def create_app(engine: Engine, token: str | None = None, command_rate_per_s: float = 20.0,
               command_burst: float = 60.0, ws_rate_per_s: float = 60.0, ws_burst: float = 200.0):
    """The station's ASGI app over a started ``engine`` (the FastAPI app wrapped in the body-size
    limit; the FastAPI object is its ``fastapi`` attribute)."""
    app = FastAPI(title="lemsim station", docs_url=None, redoc_url=None, openapi_url=None)
    buckets: dict[str, Bucket] = {}

    def authorised(headers, query) -> bool:
        if token is None:
            return True
        got = query.get("token") or ""
        auth = headers.get("authorization", "")
        if auth.lower().startswith("bearer "):
            got = auth[7:]
        return hmac.compare_digest(got.encode(), token.encode())

    @app.middleware("http")
    async def guard(request: Request, call_next):
        path = request.url.path
        if path.startswith("/api"):
            if not authorised(request.headers, request.query_params):
                return _error(401, "missing or wrong token")
            if request.method != "GET":
                key = request.client.host if request.client else "?"
                b = buckets.setdefault(key, Bucket(command_rate_per_s, command_burst))
                if not b.take():
                    return _error(429, "too many commands; slow down")
        return await call_next(request)

    @app.exception_handler(RequestValidationError)
    async def bad_request(_request, exc: RequestValidationError):
        return _error(422, _validation_text(exc))

    async def call(name: str, *args, timeout: float = 300.0):
        try:
            fut = engine.submit(getattr(engine, "cmd_" + name), *args)
            return await asyncio.wait_for(asyncio.wrap_future(fut), timeout)
        except CommandError as exc:
            return _error(409, str(exc))
        except asyncio.TimeoutError:
            return _error(504, f"{name}: the engine did not answer in {timeout:g} s")

    @app.get("/")
    async def index():
        return RedirectResponse("/instructor")

    @app.get("/instructor")
    async def instructor():
        return FileResponse(STATIC / "instructor.html")

    @app.get("/crew")
    async def crew():
        return FileResponse(STATIC / "crew.html")

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/api/status")
    async def status():
        return engine.status()

    @app.post("/api/run")
    async def run(body: schemas.RunRequest | None = None):
        return await call("run", body.rate if body else None)

    @app.post("/api/freeze")
    async def freeze():
        return await call("freeze")

    @app.post("/api/rate")
    async def rate(body: schemas.RateRequest):
        return await call("rate", body.rate)

    @app.post("/api/reset")
    async def reset(body: schemas.ResetRequest | None = None):
        return await call("reset", body.scenario if body else None)

    @app.post("/api/snapshot")
    async def snapshot(body: schemas.SnapshotRequest | None = None):
        return await call("snapshot", body.name if body else None)

    @app.get("/api/snapshots")
    async def snapshots():
        return {"snapshots": engine.snapshot_list()}

    @app.post("/api/restore")
    async def restore(body: schemas.RestoreRequest):
        return await call("restore", body.name)

    @app.get("/api/malfunctions")
    async def malfunctions():
        return {"catalogue": [m.to_json() for m in engine.catalogue.values()],
                "active": sorted(engine.active), "armed": [a.to_json() for a in engine.armed],
                "source": "lemsim.sim.malfunctions" if _registry_loaded() else "stand-in (switch leaves)"}

    @app.post("/api/malfunctions")
    async def malfunction(body: schemas.MalfunctionRequest):
        return await call("malfunction", body.action, body.name, body.when.model_dump() if body.when else None)

    @app.get("/api/channels")
    async def channels():
        cmap = channel_map()
        out = []
        for n in engine.channel_names:
            c = cmap.get(n)
            out.append({"name": n, "unit": c.unit if c else "", "frame": c.frame if c else "",
                        "description": c.description if c else ""})
        return {"channels": out}

    @app.get("/api/scenarios")
    async def scenarios():
        return {"scenarios": station_scenarios(), "current": engine.scn.name}

    @app.get("/api/history")
    async def history(channel: list[str] = Query(default=[], max_length=16), span_s: float = Query(120.0, gt=0, le=3600)):
        unknown = [c for c in channel if c not in set(engine.channel_names)]
        if unknown:
            return _error(404, f"unknown channel(s): {', '.join(unknown[:5])}")
        return engine.history(channel, span_s)

    @app.get("/api/events")
    async def events(since: int = 0):
        return {"events": [e for e in list(engine.events) if e["seq"] > since]}

    @app.websocket("/ws")
    async def ws(sock: WebSocket):
        if not authorised(sock.headers, sock.query_params):
            await sock.close(code=1008)
            return
        await sock.accept()
        sub = {"channels": [], "period": 0.1}
        bucket = Bucket(ws_rate_per_s, ws_burst)
        lock = asyncio.Lock()

        async def send(obj):
            async with lock:
                await sock.send_text(json.dumps(obj, allow_nan=False))

        async def error(text):
            await send({"type": "error", "error": text})

        async def sender():
            last_seq, last_event = -1, max([e["seq"] for e in engine.events], default=0)
            while True:
                await asyncio.sleep(sub["period"])
                latest = engine.latest
                if latest is not None and latest["seq"] != last_seq and sub["channels"]:
                    vals = latest["values"]
                    await send({"type": "frame", "seq": latest["seq"], "frame": latest["frame"],
                                "time_s": latest["time_s"], "mode": engine.mode,
                                "values": {c: _clean(vals[c]) for c in sub["channels"] if c in vals}})
                    last_seq = latest["seq"]
                for e in [e for e in list(engine.events) if e["seq"] > last_event]:
                    await send({"type": "event", **e})
                    last_event = e["seq"]

        task = asyncio.create_task(sender())
        await send({"type": "hello", "scenario": engine.scn.name, "mode": engine.mode,
                    "channels": len(engine.channel_names)})
        try:
            while True:
                msg = await sock.receive()
                if msg["type"] == "websocket.disconnect":
                    break
                text = msg.get("text")
                if text is None:
                    text = (msg.get("bytes") or b"").decode("utf-8", "replace")
                if not bucket.take():
                    await error("too many messages; slow down")
                    continue
                if len(text.encode("utf-8", "replace")) > schemas.MAX_WS_MESSAGE_BYTES:
                    await error(f"message over {schemas.MAX_WS_MESSAGE_BYTES} bytes")
                    continue
                try:
                    m = _WS.validate_json(text)
                except ValidationError as exc:
                    await error(_validation_text(exc))
                    continue
                if isinstance(m, schemas.Subscribe):
                    names = set(engine.channel_names)
                    unknown = [c for c in m.channels if c not in names]
                    if unknown:
                        await error(f"unknown channel(s): {', '.join(unknown[:5])}")
                        continue
                    sub["channels"], sub["period"] = list(dict.fromkeys(m.channels)), 1.0 / m.rate_hz
                    await send({"type": "subscribed", "channels": sub["channels"], "rate_hz": m.rate_hz})
                elif isinstance(m, schemas.Ping):
                    await send({"type": "pong"})
                else:
                    try:
                        fut = engine.submit(engine.cmd_crew, m.model_dump(exclude={"type"}))
                        await asyncio.wait_for(asyncio.wrap_future(fut), 30.0)
                    except (CommandError, ValueError, asyncio.TimeoutError) as exc:
                        await error(str(exc) or "crew input refused")
        except WebSocketDisconnect:
            pass
        finally:
            task.cancel()

    app_limited = BodyLimit(app, schemas.MAX_HTTP_BODY_BYTES)
    app_limited.fastapi = app
    return app_limited


def _registry_loaded() -> bool:
    try:
        import lemsim.sim.malfunctions  # noqa: F401, PLC0415

        return True
    except ImportError:
        return False


LOOPBACK = ("127.0.0.1", "localhost", "::1")


def serve(scenario: str, host: str = "127.0.0.1", port: int = 8440, allow_remote: bool = False,
          token: str | None = None, out_dir: str | Path | None = "runs/station", rate: str = "1",
          log=print) -> None:
    """Build, compile and serve until interrupted (the CLI's ``lemsim serve``)."""
    import secrets

    import uvicorn

    if host not in LOOPBACK:
        if not allow_remote:
            raise CommandError(f"--host {host} serves other machines: add --allow-remote (a token is then required)")
        token = token or secrets.token_urlsafe(18)
    engine = Engine(scenario, out_dir=out_dir, rate=rate).start()
    app = create_app(engine, token=token)
    q = f"?token={token}" if token else ""
    log(f"lemsim station: scenario {engine.scn.name} compiled in {engine.compile_s:.1f} s")
    log(f"  instructor: http://{host}:{port}/instructor{q}")
    log(f"  crew:       http://{host}:{port}/crew{q}")
    try:
        uvicorn.run(app, host=host, port=port, log_level="warning", ws_max_size=1 << 20, ws_ping_interval=20)
    finally:
        engine.stop()
