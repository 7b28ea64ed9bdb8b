"""``sgdt serve``: the operator's console in a browser (sgdt.console)."""

from __future__ import annotations

import sys

from sgdt.cli._options import Config
from sgdt.cli._common import stdout

SERVE = Config("sgdt.console.serve", "ServeConfig")  # where it listens
LIMITS = Config("sgdt.console.app", "Limits")  # what a request may carry


def serve(
    host: str = SERVE.option("host"),
    port: int = SERVE.option("port"),
    max_body: int = LIMITS.option("max_body"),
    max_guidance: int = LIMITS.option("max_guidance"),
    max_fps: float = LIMITS.option("max_fps"),
    preload: bool = SERVE.option("preload"),
) -> None:
    """The operator's console: open the printed address (it carries the access token) to
    start episodes, watch both arms, follow the plan, give guidance, pause and stop."""
    from sgdt.console.app import Limits
    from sgdt.console.serve import ServeConfig, serve as run

    def announce(text: str) -> None:  # at once: a script may be waiting for the address
        stdout(text)
        sys.stdout.flush()

    limits = Limits(max_body=max_body, max_guidance=max_guidance, max_fps=max_fps)
    run(ServeConfig(host=host, port=port, preload=preload, limits=limits), announce=announce)
