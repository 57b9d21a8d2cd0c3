"""The uvicorn server of the grasp service: :func:`run_server` and :class:`DrainingServer`.

Shutdown (SIGINT / SIGTERM, or :meth:`DrainingServer.handle_exit`): the service first refuses new plan
requests on connections that are still open (503 "shutting down", ``Connection: close``) and reports not
ready; uvicorn then stops accepting connections and waits for every accepted request, each of which is
bounded by its read and plan time limits, so every accepted request gets an answer (grasps, or a refusal)
before the process exits.
"""

from __future__ import annotations

import asyncio
import signal
import sys
import threading
from collections.abc import Callable
from typing import Any

import uvicorn

from pcfgrasp.service.app import GraspService, create_app
from pcfgrasp.service.errors import one_line
from pcfgrasp.service.settings import ServiceSettings

__all__ = ["DrainingServer", "run_server"]


class DrainingServer(uvicorn.Server):
    """uvicorn's server that drains the grasp service (:meth:`GraspService.drain
    <pcfgrasp.service.app.GraspService.drain>`) before uvicorn's own graceful shutdown.

    Args:
        config: the uvicorn configuration.
        service: the application's service state.
    """

    def __init__(self, config: uvicorn.Config, service: GraspService) -> None:
        super().__init__(config)
        self.service = service
        self._loop: asyncio.AbstractEventLoop | None = None

    def handle_exit(self, sig: int, frame: Any) -> None:
        """Drain the service, then let uvicorn stop (callable from any thread)."""
        if self._loop is not None and self._loop.is_running():
            self._loop.call_soon_threadsafe(self.service.drain)
        else:
            self.service.drain()
        super().handle_exit(sig, frame)

    async def serve(self, sockets: list[Any] | None = None) -> None:
        """uvicorn's ``serve``, remembering the event loop for :meth:`handle_exit`."""
        self._loop = asyncio.get_running_loop()
        await super().serve(sockets)


class _Stopped(Exception):
    """SIGTERM after the graceful shutdown."""


def _stopped(signum: int, frame: Any) -> None:
    raise _Stopped


def run_server(
    settings: ServiceSettings,
    loader: Callable[[], Any],
    *,
    log_level: str = "info",
    access_log: bool = True,
    sockets: list[Any] | None = None,
    on_server: Callable[[Any], None] | None = None,
) -> int:
    """Serve the application until SIGINT / SIGTERM (or ``server.should_exit``), then drain and stop.

    Args:
        settings: a :class:`~pcfgrasp.service.settings.ServiceSettings`.
        loader: ``loader() -> planner`` (:func:`pcfgrasp.service.app.create_app`).
        log_level: uvicorn's log level.
        access_log: log one line per request (method, path and status; never headers, so never the token).
        sockets: already bound sockets to serve on instead of ``settings.host`` / ``port`` (tests).
        on_server: called with the uvicorn server before it starts (tests stop it with
            ``server.handle_exit``).

    Returns:
        0 after a shutdown (SIGTERM, or ``should_exit``), 1 when the planner failed to load. After SIGINT the
        ``KeyboardInterrupt`` propagates (the command's status 130).
    """
    failed: list[BaseException] = []

    def load_failed(exc: BaseException) -> None:
        failed.append(exc)
        server.should_exit = True  # the server below, running by the time the planner fails to load

    app = create_app(settings, loader, on_load_error=load_failed)
    config = uvicorn.Config(
        app, host=settings.host, port=settings.port, log_level=log_level, access_log=access_log,
        limit_concurrency=settings.max_connections, server_header=False, lifespan="on",
        # every accepted request is answered within its read and plan limits: wait for all of them
        timeout_graceful_shutdown=int(settings.read_timeout_s + settings.timeout_s + 2),
    )
    server = DrainingServer(config, app.state.service)
    if on_server is not None:
        on_server(server)
    # uvicorn re-raises the signal that stopped it once it has shut down; SIGTERM then ends here, with
    # status 0 (SIGINT stays a KeyboardInterrupt: the command's status 130)
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _stopped)
    try:
        server.run(sockets=sockets)
    except _Stopped:
        pass
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    if failed:
        print(f"pcfgrasp serve: error: the planner failed to load: {one_line(failed[0])}", file=sys.stderr)
        return 1
    return 0
