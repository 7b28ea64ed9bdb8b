"""``sgdt serve``: the console on uvicorn, behind a random token printed at start."""

from __future__ import annotations

import ipaddress
import secrets
import socket
import sys
from dataclasses import dataclass
from typing import Callable, Optional

from sgdt.errors import InputError, ResourceError

LOOPBACK = "127.0.0.1"


@dataclass(frozen=True)
class ServeConfig:
    """Where the console listens and what it accepts."""

    host: str = "127.0.0.1"
    """Address to bind; anything but a loopback address is reachable from the network (a
    warning says so)."""
    port: int = 8765
    """TCP port (0: any free one)."""
    max_body: int = 16384
    """Bytes of a request body."""
    max_guidance: int = 400
    """Characters of one guidance sentence."""
    max_fps: float = 15.0
    """Frames per second sent to each tab at most."""
    preload: bool = True
    """Load the planner's and the guidance compiler's models at start, so the first episode
    and the first sentence do not wait for them."""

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


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def bind(host: str, port: int) -> socket.socket:
    """A listening socket, or a message naming what is wrong with the address."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise InputError(f"port must be 0-65535, not {port!r}")
    try:
        family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]
    except socket.gaierror as exc:
        raise InputError(f"cannot bind to host {host!r}: {exc.strerror}") from None
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise ResourceError(f"cannot listen on {host}:{port}: {exc.strerror}"
                            + ("; pass another --port" if exc.errno == 98 else "")) from None
    sock.listen(64)
    sock.set_inheritable(True)
    return sock


def serve(config: ServeConfig = ServeConfig(), *, token: Optional[str] = None,
          announce: Callable[[str], None] = print, console=None) -> None:
    """Serve the console until Ctrl-C, then stop the episode and return (SIGTERM: the same
    clean shutdown, then uvicorn ends the process by the signal, exit 143)."""
    import uvicorn

    from sgdt.console.app import Console, Limits, create_app

    token = token or secrets.token_urlsafe(24)
    sock = bind(config.host, config.port)
    host, port = sock.getsockname()[:2]
    if not is_loopback(config.host):
        print(f"warning: the console listens on {config.host}, reachable from the network; "
              "anyone with the token can move the robots", file=sys.stderr)
    console = console or Console(Limits(config.max_body, config.max_guidance, config.max_fps))
    if config.preload:
        _preload()
    shown = f"[{host}]" if ":" in host else host
    announce(f"sgdt console: http://{shown}:{port}/?token={token}")
    server = uvicorn.Server(uvicorn.Config(create_app(console, token), log_level="warning",
                                           ws="websockets-sansio", lifespan="on",
                                           timeout_graceful_shutdown=3))
    try:
        server.run(sockets=[sock])
    except KeyboardInterrupt:  # uvicorn raises Ctrl-C again once it has shut down cleanly
        pass
    announce("sgdt console: stopped" + (f"; {console.closing_note}" if console.closing_note
                                        else ""))


def _preload() -> None:
    """The models of the planner, its execution replans and the guidance compiler, loaded
    in the background while the server starts."""
    from sgdt.monitor.watch import replan_adapter
    from sgdt.planner.adapter import DEFAULT_ADAPTER
    from sgdt.planner.backend import preload_llm
    from sgdt.planner.compile import compiler_llm_settings
    from sgdt.planner.loop import PlannerConfig

    config = PlannerConfig()
    name, default = replan_adapter(config)
    for adapter, default in ((config.adapter, DEFAULT_ADAPTER), (name, default)):
        preload_llm(model=config.model, n_ctx=config.n_ctx, seed=config.seed, adapter=adapter,
                    default_adapter=default)
    try:
        preload_llm(**compiler_llm_settings(config))
    except Exception:  # a missing compiler adapter is said when guidance is compiled
        pass
