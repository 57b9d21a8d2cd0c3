"""``pcfgrasp serve``: run the grasp service (:mod:`pcfgrasp.service.app`) on uvicorn.

``pcfgrasp serve [--host 127.0.0.1] [--port 8765] [--weights NAME | --checkpoint PATH] [--token-file F]
[--max-body-mb 64] [--timeout-s 30] [--read-timeout-s 10] [--queue 8] [planner options]`` loads the planner
the way ``pcfgrasp predict`` does (the same options and defaults: :func:`pcfgrasp.inference.planner.
load_planner`), binds to loopback unless told otherwise and serves until SIGINT / SIGTERM. On either signal
it stops accepting connections, refuses new plan requests on open connections (503) and finishes every
accepted one (each is bounded by its read and plan time limits) before it exits: with status 0 after
SIGTERM, 130 after SIGINT (Ctrl-C). A planner that fails to load ends it with status 1.

FastAPI, uvicorn, python-multipart and prometheus-client come with ``pip install "pcfgrasp[serve]"``;
without them the command says so in one line and exits with status 1.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys

__all__ = ["REQUIRED", "missing_packages", "register"]

#: (import name, distribution) of what ``pcfgrasp serve`` needs.
REQUIRED: tuple[tuple[tuple[str, ...], str], ...] = (
    (("fastapi",), "fastapi"),
    (("uvicorn",), "uvicorn"),
    (("python_multipart", "multipart"), "python-multipart"),
    (("prometheus_client",), "prometheus-client"),
)


#: ServiceSettings fields -> the options that set them.
_FLAGS: tuple[tuple[str, str], ...] = (
    ("host", "--host"), ("port", "--port"), ("max_points", "--max-points"), ("max_pixels", "--max-pixels"),
    ("queue_size", "--queue"), ("max_connections", "--max-connections"),
)


def missing_packages() -> list[str]:
    """The distributions of :data:`REQUIRED` that are not installed."""
    return [dist for names, dist in REQUIRED
            if not any(importlib.util.find_spec(n) is not None for n in names)]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``serve`` to the top-level CLI."""
    from pcfgrasp.inference.cli import _add_planner_arguments

    p = subparsers.add_parser(
        "serve",
        help="run the grasp planner as an HTTP service for robot stacks (pip install \"pcfgrasp[serve]\")",
        description="Serve grasp plans over HTTP: POST /v1/plan (depth + K + mask/segmap), POST "
                    "/v1/plan/points, GET /health/live, /health/ready, /metrics and / (the latest plan "
                    "in 3-D). Loads the planner once; plans one request at a time behind a bounded queue. "
                    "Formats and security defaults: docs/service.md.",
    )
    n = p.add_argument_group("service")
    n.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1: this computer only; 0.0.0.0 for every "
                        "interface, with --token-file)")
    n.add_argument("--port", type=int, default=8765, help="TCP port (default 8765)")
    n.add_argument("--token-file", default=None, metavar="F",
                   help="file holding a bearer token that every request but the health checks must send "
                        "(Authorization: Bearer <token>)")
    n.add_argument("--max-body-mb", type=float, default=64.0, metavar="MB",
                   help="largest request body in MiB (default 64); NPZ arrays may inflate to 4x that")
    n.add_argument("--max-points", type=int, default=2_000_000, metavar="N",
                   help="most points per request (default 2000000)")
    n.add_argument("--max-pixels", type=int, default=4096 * 4096, metavar="N",
                   help="most pixels per image (default 4096x4096)")
    n.add_argument("--timeout-s", type=float, default=30.0, metavar="S",
                   help="time limit of one plan request from arrival to answer, queue wait included "
                        "(default 30; 504 beyond)")
    n.add_argument("--read-timeout-s", type=float, default=10.0, metavar="S",
                   help="time limit for receiving a request body (default 10; 408 beyond)")
    n.add_argument("--queue", type=int, default=8, metavar="N",
                   help="plan requests that may wait while one plans (default 8); more get 503 with "
                        "Retry-After")
    n.add_argument("--max-connections", type=int, default=64, metavar="N",
                   help="concurrent connections (default 64; 503 beyond)")
    n.add_argument("--no-page", action="store_true", help="do not serve the page of the latest plan at /")
    n.add_argument("--log-level", default="info", choices=("critical", "error", "warning", "info", "debug"),
                   help="uvicorn log level (default info)")
    n.add_argument("--no-access-log", action="store_true", help="do not log one line per request")
    i = p.add_argument_group("input")
    i.add_argument("--z-range", type=float, nargs=2, default=(0.2, 1.8), metavar=("MIN", "MAX"),
                   help="depth window in metres (default 0.2 1.8)")
    i.add_argument("--collision", dest="collision", action="store_true", default=True,
                   help="reject grasps that collide with the scene (the default; per request: ?collision=)")
    i.add_argument("--no-collision", dest="collision", action="store_false",
                   help="skip the collision filter by default")
    _add_planner_arguments(p)
    p.set_defaults(func=_serve)


def _serve(args: argparse.Namespace) -> int:
    missing = missing_packages()
    if missing:
        print(f"pcfgrasp serve: error: missing {', '.join(missing)}: pip install \"pcfgrasp[serve]\"",
              file=sys.stderr)
        return 1
    import functools

    from pcfgrasp.inference.cli import _planner_config
    from pcfgrasp.inference.planner import load_planner
    from pcfgrasp.service.server import run_server
    from pcfgrasp.service.settings import ServiceSettings, is_loopback, read_token_file

    config = _planner_config(args, args.collision, z_range=tuple(args.z_range))
    token = None
    if args.token_file is not None:
        token, warning = read_token_file(args.token_file)
        if warning:
            print(f"pcfgrasp serve: warning: {warning}", file=sys.stderr)
    for name in ("max_body_mb", "timeout_s", "read_timeout_s"):
        value = getattr(args, name)
        if not value > 0:
            raise ValueError(f"--{name.replace('_', '-')}: expected a positive number, got {value}")
    try:
        settings = ServiceSettings(
            host=args.host, port=args.port, token=token, max_body_bytes=int(args.max_body_mb * 2**20),
            max_decoded_bytes=int(4 * args.max_body_mb * 2**20), max_points=args.max_points,
            max_pixels=args.max_pixels, timeout_s=args.timeout_s, read_timeout_s=args.read_timeout_s,
            queue_size=args.queue, max_connections=args.max_connections, page=not args.no_page,
        )
    except ValueError as exc:  # the settings' field names, as the command line spells them
        message = str(exc)
        for field, flag in _FLAGS:
            if message.startswith(f"{field}:"):
                message = flag + message[len(field):]
        raise ValueError(message) from None
    if not is_loopback(settings.host) and token is None:
        print(f"pcfgrasp serve: warning: serving on {settings.host} without --token-file: anyone who reaches "
              "the port can plan and read the latest plan", file=sys.stderr)
    loader = functools.partial(load_planner, args.weights, args.checkpoint, args.allow_untrained, config,
                               args.device)
    return run_server(settings, loader, log_level=args.log_level, access_log=not args.no_access_log)
