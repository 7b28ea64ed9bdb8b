"""The console's web application (Starlette): one page, a JSON API and one WebSocket stream.

Routes (every one behind the token, :class:`TokenGate`):

    GET  /                      the page (open it as /?token=T)
    GET  /api/state             the episode as a new tab sees it
    POST /api/episodes          start an episode: {task, items, seed, checkpoint, planner, pace,
                                disturb}; 409 while one runs
    POST /api/control           {"action": "pause" | "resume" | "stop"}
    POST /api/disturb           {"kind": "drop" | "knock" | "move" | "block" | "remove"}
    POST /api/guidance          {"text": ...}: the compiled edits in words, or the refusal and
                                its reason; nothing is applied until confirmed
    POST /api/guidance/{id}     {"confirm": true | false}
    GET  /api/episode.gif       the episode's GIF (its frames so far)
    WS   /api/stream            JSON messages (snapshot, state, plan, timeline, report) and
                                binary frames (8-byte render time, 4-byte step, a JPEG)

HTTP statuses: 200 done; 400 a body or field that is wrong (the message names it); 403 a
missing or wrong token, or a WebSocket from another origin (nothing else is said); 404 no such
route or guidance; 409 an episode already runs, or none does; 413 a body over the cap; 422
guidance that is empty or over its length cap; 503 a model or checkpoint that is missing;
500 a bug (its one-line message, never a traceback).
"""

from __future__ import annotations

import asyncio
import hmac
import itertools
import json
import sys
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

from sgdt.console.episode import Episode, EpisodeConfig
from sgdt.console.hub import Hub
from sgdt.errors import InputError, ResourceError, SgdtError

PAGE = Path(__file__).with_name("page")
CONTROLS = ("pause", "resume", "stop")


@dataclass(frozen=True)
class Limits:
    """What a request may carry, and what a tab is sent."""

    max_body: int = 16384
    """Bytes of a request body."""
    max_guidance: int = 400
    """Characters of one guidance sentence (at most what the guidance compiler reads)."""
    max_fps: float = 15.0
    """Frames per second sent to each tab at most (the episode renders one per control step:
    10 a second in real time, more when it runs faster)."""

    def __post_init__(self) -> None:
        for name in ("max_body", "max_guidance"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"{name} must be a whole number above 0, not {value!r}")
        if not self.max_fps > 0:
            raise InputError(f"max_fps must be above 0, not {self.max_fps!r}")
        from sgdt.planner.compile import MAX_GUIDANCE_CHARS

        if self.max_guidance > MAX_GUIDANCE_CHARS:
            raise InputError(f"max_guidance is at most {MAX_GUIDANCE_CHARS} (what the guidance "
                             f"compiler reads), not {self.max_guidance}")


class Refused(Exception):
    """A request refused with an HTTP status and a message for the page."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status, self.message = status, message


class Console:
    """The server's one episode at a time, its watchers and the operator's pending guidance."""

    def __init__(self, limits: Limits | None = None, planner_config=None):
        self.limits = limits or Limits()
        self.hub = Hub()
        self.episode: Episode | None = None
        self.pending: dict[str, dict] = {}
        self._ids = itertools.count(1)
        self._planner_config = planner_config
        self._lock = threading.Lock()
        self._compiling = threading.Lock()  # one sentence at a time through the compiler
        self._gifs = tempfile.TemporaryDirectory(prefix="sgdt-console-")
        self.closing_note = ""

    # -- episodes -----------------------------------------------------------------------------
    def start(self, config: EpisodeConfig) -> Episode:
        with self._lock:
            if self.episode is not None and self.episode.running:
                raise Refused(409, f"an episode is running ({self.episode.config.task}, seed "
                                   f"{self.episode.config.seed}, {self.episode.state}); stop "
                                   "it before starting another")
            if config.checkpoint and not (Path(config.checkpoint) /
                                          "model.safetensors").is_file():
                raise Refused(503, f"no GCDT checkpoint at {config.checkpoint} "
                                   "(a folder with model.safetensors)")
            episode = Episode(config, self.hub.publish, self.hub.publish_frame)
            self.episode = episode
            self.pending.clear()
        self.hub.publish(episode.snapshot())
        episode.start()
        return episode

    def require_running(self) -> Episode:
        episode = self.episode
        if episode is None or not episode.running:
            raise Refused(409, "no episode is running; start one first")
        return episode

    def snapshot(self) -> dict:
        if self.episode is None:
            return {"type": "snapshot", "state": "idle", "plan": [], "timeline": [],
                    "report": {}, "error": "", "config": EpisodeConfig().to_dict(),
                    "robots": [], "recipe": [], "gif": False}
        return self.episode.snapshot()

    def shutdown(self, timeout: float = 10.0) -> str:
        """Stop the episode (the arms hold still) and wait for its thread; what happened."""
        episode, note = self.episode, ""
        if episode is not None and episode.running:
            episode.stop()
            episode.thread.join(timeout)
            step = episode.env.t if episode.env is not None else 0
            note = (f"the episode was stopped at step {step}" if not episode.running else
                    f"the episode did not stop within {timeout:.0f} s ({episode.state})")
        self._gifs.cleanup()
        self.closing_note = note
        return note

    # -- guidance -----------------------------------------------------------------------------
    def compile(self, text: str) -> dict:
        """Compile the operator's words against the episode's problem as it stands now
        (blocking: run it off the event loop), one sentence at a time. Holds the compiler
        model's lock only while the model writes; nobody waits for the operator's answer."""
        episode = self.require_running()
        if not self._compiling.acquire(blocking=False):
            raise Refused(409, "another guidance sentence is being compiled; wait for it")
        try:
            from sgdt.planner.compile import guide
            from sgdt.sim.reach import item_reach

            env = episode.env
            problem = env.problem if env is not None else episode.problem

            try:
                compiled = guide(problem, text, config=self._planner_config,
                                 reaches=item_reach)
            except ResourceError as exc:
                raise Refused(503, exc.message) from None
            except SgdtError as exc:  # refused, or words that are no edit of the problem
                if episode is self.episode:  # every tab sees it, not only the one that asked
                    episode.note({"kind": "guidance-refused", "text": text,
                                  "refused": exc.message})
                return {"refused": exc.message, "text": text}
        finally:
            self._compiling.release()
        ident = str(next(self._ids))
        lines = [e.line() for e in compiled.edits]
        with self._lock:
            self.pending[ident] = {"episode": episode, "text": text, "edits": lines}
        return {"id": ident, "text": text, "edits": lines, "words": compiled.words(),
                "summary": compiled.summary(), "seconds": round(compiled.seconds, 3)}

    def answer(self, ident: str, confirm: bool) -> dict:
        from sgdt.monitor.watch import Said

        with self._lock:
            entry = self.pending.pop(ident, None)
        if entry is None:
            raise Refused(404, f"no guidance {ident!r} waits for an answer")
        episode = entry["episode"]
        if episode is not self.episode or not episode.running:
            raise Refused(409, "the episode that guidance was compiled for has ended")
        if not confirm:
            episode.note({"kind": "guidance-cancelled", "text": entry["text"]})
            return {"cancelled": True}
        episode.note({"kind": "guidance-confirmed", "text": entry["text"],
                      "edits": entry["edits"]})
        episode.say(Said(entry["text"], "\n".join(entry["edits"])))
        return {"confirmed": True}


# -- the ASGI layer ----------------------------------------------------------------------------
class TokenGate:
    """ASGI middleware: every request and the stream carry the token (header ``X-Sgdt-Token``
    or query ``token``), compared in constant time; a WebSocket's Origin must be the page's
    own; a body over ``max_body`` bytes is refused before it is read to the end. A refusal
    says nothing: 403 and an empty body."""

    def __init__(self, app, token: str, max_body: int):
        self.app, self.token, self.max_body = app, token.encode(), max_body

    def _has_token(self, scope) -> bool:
        given = b""
        for name, value in scope.get("headers", ()):
            if name == b"x-sgdt-token":
                given = value
        if not given:
            query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
            given = (query.get("token") or [""])[0].encode("utf-8", "replace")
        return hmac.compare_digest(given, self.token)

    @staticmethod
    def _same_origin(scope) -> bool:
        headers = dict(scope.get("headers", ()))
        origin, host = headers.get(b"origin", b"").decode("latin-1"), headers.get(b"host", b"")
        parts = urlsplit(origin)
        return parts.scheme in ("http", "https") and parts.netloc.encode("latin-1") == host

    async def __call__(self, scope, receive, send):
        kind = scope["type"]
        if kind == "lifespan":
            return await self.app(scope, receive, send)
        if kind == "websocket":
            if not self._has_token(scope) or not self._same_origin(scope):
                await receive()  # the connect message
                await send({"type": "websocket.close", "code": 1008})  # -> HTTP 403
                return
            return await self.app(scope, receive, send)
        if not self._has_token(scope):
            return await _bare(send, 403)
        length = dict(scope.get("headers", ())).get(b"content-length")
        if length is not None and not length.isdigit():
            return await _bare(send, 400)
        if length is not None and int(length) > self.max_body:
            return await _bare(send, 413)
        seen = 0

        async def capped():
            nonlocal seen
            message = await receive()
            seen += len(message.get("body", b""))
            if seen > self.max_body:
                raise Refused(413, f"the request body is over {self.max_body} bytes")
            return message
        try:
            return await self.app(scope, capped, send)
        except Exception as exc:  # answered already (500 with its one line); log one line too
            print(f"sgdt console: internal error on {scope.get('path')}: "
                  f"{type(exc).__name__}: {exc}", file=sys.stderr)


async def _bare(send, status: int) -> None:
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-length", b"0")]})
    await send({"type": "http.response.body", "body": b""})


def page_html(limits: Limits = Limits()) -> str:
    """The page, its script and style inlined (one request, behind the token like all)."""
    html = (PAGE / "index.html").read_text()
    return (html.replace("/*STYLE*/", (PAGE / "console.css").read_text())
            .replace("/*SCRIPT*/", (PAGE / "console.js").read_text())
            .replace('maxlength="400"', f'maxlength="{limits.max_guidance}"'))


def create_app(console: Console, token: str):
    """The ASGI application around ``console``, behind ``token``."""
    from contextlib import asynccontextmanager

    from starlette.applications import Starlette
    from starlette.requests import Request
    from starlette.responses import HTMLResponse, JSONResponse, Response
    from starlette.routing import Route, WebSocketRoute
    from starlette.websockets import WebSocket, WebSocketDisconnect

    limits = console.limits

    async def body_of(request: Request) -> dict:
        raw = await request.body()
        try:
            data = json.loads(raw or b"{}")
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise Refused(400, f"the request body is not JSON: {exc}") from None
        if not isinstance(data, dict):
            raise Refused(400, "the request body must be a JSON object")
        return data

    def field(data: dict, name: str, kind: type):
        value = data.get(name)
        if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
            raise Refused(400, f"the request needs {name!r} as a {kind.__name__}")
        return value

    async def page(request: Request):
        return HTMLResponse(page_html(limits), headers={"Cache-Control": "no-store",
                                                  "Referrer-Policy": "no-referrer"})

    async def state(request: Request):
        return JSONResponse(console.snapshot())

    async def start(request: Request):
        data = await body_of(request)
        try:
            config = EpisodeConfig.from_json(data)
        except InputError as exc:
            raise Refused(400, exc.message) from None
        episode = console.start(config)
        return JSONResponse({"started": True, "config": episode.config.to_dict()})

    async def control(request: Request):
        action = field(await body_of(request), "action", str)
        if action not in CONTROLS:
            raise Refused(400, f"action must be one of {', '.join(CONTROLS)}, not {action!r}")
        episode = console.require_running()
        getattr(episode, action)()
        return JSONResponse({"action": action, "state": episode.state})

    async def disturb(request: Request):
        kind = field(await body_of(request), "kind", str)
        episode = console.require_running()
        try:
            episode.disturb(kind)
        except InputError as exc:
            raise Refused(400, exc.message) from None
        return JSONResponse({"queued": kind})

    async def guidance(request: Request):
        text = field(await body_of(request), "text", str).strip()
        if not text:
            raise Refused(422, "the guidance is empty")
        if len(text) > limits.max_guidance:
            raise Refused(422, f"the guidance is {len(text)} characters; at most "
                               f"{limits.max_guidance}")
        return JSONResponse(await asyncio.to_thread(console.compile, text))

    async def answer(request: Request):
        confirm = field(await body_of(request), "confirm", bool)
        return JSONResponse(console.answer(request.path_params["ident"], confirm))

    async def gif(request: Request):
        episode = console.episode
        if episode is None or not episode.gif_frames:
            raise Refused(409, "no episode has frames yet")
        path = Path(console._gifs.name) / "episode.gif"
        await asyncio.to_thread(episode.write_gif, path)
        name = f"sgdt-{episode.config.task}-{episode.config.seed}.gif"
        return Response(path.read_bytes(), media_type="image/gif",
                        headers={"Content-Disposition": f'attachment; filename="{name}"'})

    async def stream(websocket: WebSocket):
        await websocket.accept()
        sub = console.hub.subscribe()
        closed = asyncio.Event()

        async def read() -> None:  # only to learn that the tab went away
            try:
                while True:
                    if (await websocket.receive())["type"] == "websocket.disconnect":
                        break
            except Exception:
                pass
            closed.set()
            sub.closed = True
            sub.wake.set()

        reader = asyncio.create_task(read())
        try:
            await websocket.send_text(json.dumps(console.snapshot(), default=str))
            while not closed.is_set():
                for item in await sub.next(1.0 / limits.max_fps):
                    if closed.is_set():
                        break
                    if isinstance(item, bytes):
                        await websocket.send_bytes(item)
                    else:
                        await websocket.send_text(item)
                if sub.overflowed:
                    await websocket.close(1013)  # it reconnects and takes a snapshot
                    break
        except (WebSocketDisconnect, RuntimeError, OSError):
            pass  # a tab that went away: the episode goes on
        finally:
            console.hub.unsubscribe(sub)
            reader.cancel()

    async def refused(request: Request, exc: Refused):
        return JSONResponse({"error": exc.message}, status_code=exc.status)

    async def not_found(request: Request, exc):
        return JSONResponse({"error": f"no such page: {request.url.path}"}, status_code=404)

    async def failed(request: Request, exc: Exception):
        return JSONResponse({"error": f"internal error: {type(exc).__name__}: {exc}"},
                            status_code=500)

    @asynccontextmanager
    async def lifespan(app):
        console.hub.attach(asyncio.get_running_loop())
        yield
        await asyncio.to_thread(console.shutdown)

    app = Starlette(routes=[Route("/", page), Route("/api/state", state),
                            Route("/api/episodes", start, methods=["POST"]),
                            Route("/api/control", control, methods=["POST"]),
                            Route("/api/disturb", disturb, methods=["POST"]),
                            Route("/api/guidance", guidance, methods=["POST"]),
                            Route("/api/guidance/{ident}", answer, methods=["POST"]),
                            Route("/api/episode.gif", gif),
                            WebSocketRoute("/api/stream", stream)],
                    exception_handlers={Refused: refused, 404: not_found, 405: not_found,
                                        Exception: failed},
                    lifespan=lifespan)
    return TokenGate(app, token, limits.max_body)
