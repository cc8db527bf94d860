"""The HTTP + WebSocket server of `appl ui`: serves the one static page and streams the session to every page.

GET / is the page; /ws is the WebSocket: the server sends "world" (on connect and on a world change) and
"frame" messages (after every simulation tick, at least every 250 ms), "error" for a refused message and
"pong"; the page sends the messages of appl.ui.protocol. A WebSocket from another site's page (an Origin that is
not this server) is refused, so a web page the user visits cannot drive the robot.
"""

from __future__ import annotations

import asyncio
import json
import time
import traceback
from contextlib import asynccontextmanager
from pathlib import Path
from urllib.parse import urlparse

from fastapi import FastAPI, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, JSONResponse

from appl.errors import ApplError
from appl.ui.protocol import MAX_BYTES, ProtocolError, RateLimiter, parse_message
from appl.ui.session import Session

STATIC = Path(__file__).with_name("static")
MIN_FRAME_GAP = 0.02  # s: at most 50 frames a second per page (every tick up to 2.5x; 4x sends every other one)
WS_MAX_BYTES = 64 * 1024  # frames above this close the connection at the WebSocket layer (1009)


def _same_origin(origin: str | None, host: str | None) -> bool:
    if not origin:
        return True  # not a browser page (a script, a test client)
    return urlparse(origin).netloc == (host or "")


def create_app(session: Session) -> FastAPI:
    @asynccontextmanager
    async def lifespan(app):
        session.start_thread()
        yield
        session.shutdown()

    app = FastAPI(title="appl ui", lifespan=lifespan, docs_url=None, redoc_url=None, openapi_url=None)
    app.state.clients = 0

    @app.get("/")
    async def index():
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    @app.get("/health")
    async def health():
        with session.lock:
            return JSONResponse({"ok": True, "clients": app.state.clients, "tick": session.tick_index,
                                 "mode": session.mode, "segments": len(session.ds)})

    @app.websocket("/ws")
    async def ws(sock: WebSocket):
        if not _same_origin(sock.headers.get("origin"), sock.headers.get("host")):
            await sock.close(code=1008)
            return
        await sock.accept()
        app.state.clients += 1
        view: dict = {}
        wake = asyncio.Event()
        limiter = RateLimiter()
        last_error = [0.0, ""]

        async def send_error(text: str) -> None:
            now = time.monotonic()
            if text == last_error[1] and now - last_error[0] < 1.0:
                return  # the same refusal at most once a second
            last_error[:] = [now, text]
            await sock.send_text(json.dumps({"type": "error", "message": text}))

        async def sender() -> None:
            last_tick, last_sent = -1, 0.0
            while True:
                try:
                    await asyncio.wait_for(wake.wait(), timeout=0.01)
                except asyncio.TimeoutError:
                    pass
                forced = wake.is_set()
                wake.clear()
                now = time.monotonic()
                tick = session.tick_index
                if not forced and (now - last_sent < MIN_FRAME_GAP or (tick == last_tick and now - last_sent < 0.25)):
                    continue
                with session.lock:
                    frame = session.frame(view)
                    last_tick = session.tick_index
                if "world" in frame:
                    await sock.send_text(json.dumps(frame.pop("world")))
                await sock.send_text(json.dumps(frame))
                last_sent = now

        task = asyncio.create_task(sender())
        try:
            while True:
                event = await sock.receive()
                if event["type"] == "websocket.disconnect":
                    break
                text = event.get("text")
                if not limiter.allow():
                    await send_error("too many messages: at most 60 a second (bursts of 120); slow down")
                    continue
                try:
                    msg = parse_message(text if text is not None else event.get("bytes"))
                    if msg["type"] == "ping":
                        await sock.send_text(json.dumps({"type": "pong", "id": msg["id"]}))
                        continue
                    if msg["type"] == "drive":
                        session.handle(msg)  # lock-free and instant: no thread hop for the most frequent message
                        continue
                    await asyncio.to_thread(session.handle, msg)
                    wake.set()
                except ApplError as exc:
                    await send_error(str(exc).splitlines()[0][:300])
                except (ValueError, OSError) as exc:  # a learner's or a file's own complaint
                    await send_error(f"{type(exc).__name__}: {str(exc).splitlines()[0][:300]}")
                except Exception as exc:  # a bug: the page gets one line, the server's log the traceback
                    traceback.print_exc()
                    await send_error(f"internal error ({type(exc).__name__}); see the server's log")
        except WebSocketDisconnect:
            pass
        finally:
            task.cancel()
            app.state.clients -= 1

    return app


def serve(session: Session, host: str = "127.0.0.1", port: int = 8765, log_level: str = "warning") -> None:
    import uvicorn

    config = uvicorn.Config(create_app(session), host=host, port=port, log_level=log_level, ws="websockets-sansio",
                            ws_max_size=WS_MAX_BYTES, lifespan="on")
    uvicorn.Server(config).run()


__all__ = ["MAX_BYTES", "ProtocolError", "create_app", "serve"]
