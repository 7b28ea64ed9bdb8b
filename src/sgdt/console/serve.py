"""``sgdt serve``: the console on uvicorn, behind a random token printed at start."""

from __future__ import annotations

import ipaddress
import secrets
import socket
import sys
from dataclasses import dataclass, field
from typing import Callable, Optional

from sgdt.console.app import Limits
from sgdt.errors import InputError, ResourceError


@dataclass(frozen=True)
class ServeConfig:
    """Where the console listens (what requests may carry: :class:`~sgdt.console.app.Limits`)."""

    host: str = "127.0.0.1"
    """Address to bind; anything but a loopback address is reachable from the network (a
    warning says so)."""
    port: int = 8765
    """TCP port (0: any free one)."""
    preload: bool = True
    """Load the planner's and the guidance compiler's models at start, so the first episode
    and the first sentence do not wait for them."""
    limits: Limits = field(default_factory=Limits)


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

    from sgdt.console.app import Console, create_app

    token = token or secrets.token_urlsafe(24)
    sock = bind(config.host, config.port)
    host, port = sock.getsockname()[:2]
    if not is_loopback(config.host):
        print(f"warning: the console listens on {config.host}, reachable from the network; "
              "anyone with the token can move the robots", file=sys.stderr)
    console = console or Console(config.limits)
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
    for adapter, default in ((config.adapter, DEFAULT_ADAPTER), replan_adapter(config)):
        preload_llm(model=config.model, n_ctx=config.n_ctx, seed=config.seed, adapter=adapter,
                    default_adapter=default)
    try:
        preload_llm(**compiler_llm_settings(config))
    except Exception:  # a missing compiler adapter is said when guidance is compiled
        pass
