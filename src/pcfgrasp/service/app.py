"""The grasp service's FastAPI application: :func:`create_app`.

Endpoints (formats in :mod:`pcfgrasp.service.decode` and ``docs/service.md``):

=======================  ===========================================================================
``POST /v1/plan``        grasps from depth + K + mask / segmap (NPZ, JSON or multipart PNG + JSON)
``POST /v1/plan/points`` grasps from object points (or labelled scene points: scene mode)
``GET /health/live``     200 while the process serves HTTP
``GET /health/ready``    200 once the planner is loaded (503 before, and while shutting down)
``GET /metrics``         Prometheus metrics (:mod:`pcfgrasp.service.metrics`)
``GET /``                the latest plan in the interactive 3-D view of
                         :func:`pcfgrasp.visualization.save_html`
=======================  ===========================================================================

A plan answers with exactly the document ``pcfgrasp predict`` writes to ``grasps.json``
(:meth:`PlanResult.document <pcfgrasp.inference.result.PlanResult.document>`, scene mode
:meth:`ScenePlan.document <pcfgrasp.inference.scene.ScenePlan.document>`): poses in the camera frame and,
with ``T_robot_camera``, the robot frame, commanded openings, widths, scores. Planner options are query
parameters (:data:`pcfgrasp.service.decode.OPTIONS`). Every refusal is a 4xx / 5xx with a one-line JSON body
``{"error": "..."}`` naming the field, option or limit; the server keeps serving.

With a token, every endpoint but the two health checks needs ``Authorization: Bearer <token>`` (compared in
constant time; the token is never logged or echoed).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import datetime
import functools
import hmac
import json
import logging
import tempfile
import time
from collections import OrderedDict
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, Response
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from pcfgrasp.service.decode import PlanRequest, build_request, decode_body, parse_options
from pcfgrasp.service.errors import (
    BadInput,
    ClientGone,
    NotReady,
    ReadTimeout,
    ServiceError,
    TooLarge,
    Unauthorized,
    one_line,
)
from pcfgrasp.service.metrics import ServiceMetrics
from pcfgrasp.service.queue import PlanQueue
from pcfgrasp.service.settings import ServiceSettings

__all__ = ["GraspService", "create_app"]

logger = logging.getLogger("uvicorn.error.pcfgrasp")

#: Planners with per-request options kept ready (they share the loaded network).
_OPTION_PLANNERS = 16


def _json_response(doc: Any, status: int = 200, headers: dict[str, str] | None = None) -> Response:
    """A compact JSON answer (one line)."""
    body = json.dumps(doc, separators=(",", ":"), allow_nan=False)
    return Response(body, status_code=status, headers=headers, media_type="application/json")


@dataclasses.dataclass
class _Latest:
    """The latest successful plan, for the page."""

    number: int
    result: Any
    scene: bool
    kind: str
    trained: bool
    when: str


class GraspService:
    """The state of one service application: settings, metrics, queue, planner and the latest plan.

    Args:
        settings: the service settings.
        loader: ``loader() -> planner``, run once on the planning thread at start-up (e.g.
            ``lambda: load_planner(...)``). The planner needs ``plan(observation)``, ``plan_scene(observation,
            ids)``, ``config`` (a ``PlannerConfig``), ``trained``, ``source`` and, for per-request options,
            ``with_config(**changes)``, as :class:`~pcfgrasp.inference.planner.GraspPlanner` has.
        on_ready: called with the planner once it is loaded.
        on_load_error: called with the exception if loading fails (the service then stays not ready).
    """

    def __init__(
        self,
        settings: ServiceSettings,
        loader: Callable[[], Any],
        on_ready: Callable[[Any], None] | None = None,
        on_load_error: Callable[[BaseException], None] | None = None,
    ) -> None:
        self.settings = settings
        self.metrics = ServiceMetrics(settings.queue_size + 1)
        self.queue = PlanQueue(settings.queue_size, on_change=self.metrics.queue_length.set)
        self.planner: Any = None
        self.load_error: str | None = None
        self._loader = loader
        self._on_ready = on_ready
        self._on_load_error = on_load_error
        self._token = None if settings.token is None else settings.token.encode("utf-8")
        self._planners: OrderedDict[tuple[tuple[str, Any], ...], Any] = OrderedDict()
        self._plans = 0
        self._latest: _Latest | None = None
        self._page: tuple[int, str] | None = None
        self.draining = False

    # -- life cycle

    async def load(self) -> None:
        """Load the planner on the planning thread; the service is ready afterwards."""
        try:
            planner = await self.queue.call(self._loader)
        except Exception as exc:
            self.load_error = one_line(exc)
            logger.error("pcfgrasp serve: the planner failed to load: %s", self.load_error)
            if self._on_load_error is not None:
                self._on_load_error(exc)
            return
        self.planner = planner
        self.metrics.ready.set(1)
        logger.info("pcfgrasp serve: ready on %s (%r)", self.settings.url, planner)
        if self._on_ready is not None:
            self._on_ready(planner)

    def drain(self) -> None:
        """Shutting down: refuse new plan requests (503), finish the accepted ones."""
        self.draining = True
        self.queue.close()
        self.metrics.ready.set(0)

    # -- checks

    def authorize(self, request: Request) -> None:
        """Raise :class:`Unauthorized` unless the request carries the bearer token (when one is set)."""
        if self._token is None:
            return
        header = request.headers.get("authorization")
        if header is None:
            raise Unauthorized("unauthorized: missing bearer token (send the header Authorization: Bearer "
                               "<token>)")
        scheme, _, given = header.strip().partition(" ")
        if scheme.lower() != "bearer" or not given.strip():
            raise Unauthorized("unauthorized: expected the header Authorization: Bearer <token>")
        if not hmac.compare_digest(given.strip().encode("utf-8", "replace"), self._token):
            raise Unauthorized("unauthorized: wrong bearer token")

    def ready_planner(self) -> Any:
        """The loaded planner, or :class:`NotReady` (503)."""
        if self.draining:
            raise NotReady("not ready: shutting down", retry_after_s=1.0)
        if self.planner is None:
            if self.load_error is not None:
                raise NotReady(f"not ready: the planner failed to load: {self.load_error}")
            raise NotReady("not ready: loading the planner", retry_after_s=1.0)
        return self.planner

    def planner_for(self, planner: Any, options: dict[str, Any]) -> Any:
        """The planner with a request's options applied (kept for reuse; same network)."""
        if not options:
            return planner
        key = tuple(sorted(options.items()))
        if key in self._planners:
            self._planners.move_to_end(key)
            return self._planners[key]
        try:
            other = planner.with_config(**options)
        except ValueError as exc:  # PlannerConfig's range checks name the option
            raise BadInput(str(exc)) from None
        self._planners[key] = other
        while len(self._planners) > _OPTION_PLANNERS:
            self._planners.popitem(last=False)
        return other

    # -- plans

    async def read_body(self, request: Request, deadline: float) -> bytes:
        """The request body, refused early when too large and counted while read.

        Raises:
            TooLarge: ``Content-Length`` or the bytes received exceed ``max_body_bytes`` (413).
            ReadTimeout: the body was not complete by ``deadline`` (loop clock; 408).
            ClientGone: the client disconnected.
        """
        limit = self.settings.max_body_bytes
        length = request.headers.get("content-length")
        if length is not None:
            try:
                declared = int(length)
            except ValueError:
                raise BadInput(f"Content-Length: expected a number of bytes, got {length!r}") from None
            if declared > limit:
                raise TooLarge(f"body: Content-Length {declared} exceeds the limit of {limit} bytes "
                               "(--max-body-mb)")
        loop = asyncio.get_running_loop()
        chunks: list[bytes] = []
        size = 0
        stream = request.stream().__aiter__()
        while True:
            remaining = deadline - loop.time()
            try:
                if remaining <= 0:
                    raise asyncio.TimeoutError
                chunk = await asyncio.wait_for(stream.__anext__(), remaining)
            except StopAsyncIteration:
                break
            except asyncio.TimeoutError:  # the builtin TimeoutError from Python 3.11 on
                raise ReadTimeout(f"body: incomplete after {self.settings.read_timeout_s:g} s "
                                  f"(--read-timeout-s); {size} bytes received") from None
            except ClientDisconnect:
                raise ClientGone from None
            size += len(chunk)
            if size > limit:
                raise TooLarge(f"body: more than {limit} bytes (--max-body-mb)")
            chunks.append(chunk)
        return b"".join(chunks)

    def decode(self, body: bytes, content_type: str | None, kind: str, planner: Any) -> PlanRequest:
        """Body -> fields -> checked observation (runs on a helper thread, not the planning thread)."""
        pre = planner.config.preprocess
        fields = decode_body(body, content_type, self.settings)
        return build_request(fields, kind, self.settings, pre.z_range, pre.min_points)

    @staticmethod
    def run_plan(planner: Any, request: PlanRequest) -> Any:
        """The plan itself, on the planning thread."""
        if request.scene:
            return planner.plan_scene(request.observation, request.object_ids)
        return planner.plan(request.observation)

    async def plan(self, request: Request, kind: str) -> Response:
        """Answer ``POST /v1/plan`` (``kind="depth"``) or ``POST /v1/plan/points`` (``"points"``)."""
        loop = asyncio.get_running_loop()
        arrived = loop.time()
        self.authorize(request)
        base = self.ready_planner()
        planner = self.planner_for(base, parse_options(request.query_params.multi_items()))
        slot = self.queue.reserve()
        try:
            deadline = arrived + self.settings.timeout_s
            body = await self.read_body(request, min(deadline, arrived + self.settings.read_timeout_s))
            req = await run_in_threadpool(self.decode, body, request.headers.get("content-type"), kind,
                                          planner)
            try:
                result, wait_s, plan_s = await self.queue.run(
                    slot, functools.partial(self.run_plan, planner, req), deadline
                )
            except ValueError as exc:  # the planner's own input checks
                raise BadInput(str(exc)) from None
        finally:
            slot.release()
        self.metrics.plan_seconds.observe(plan_s)
        self.metrics.queue_wait.observe(wait_s)
        obs = req.observation
        meta = {"input": str(obs.source), "kind": "scene" if req.scene else obs.kind,
                "untrained": not planner.trained, "config": dataclasses.asdict(planner.config)}
        doc = result.document(meta)
        self._plans += 1
        self._latest = _Latest(self._plans, result, req.scene, obs.kind, bool(planner.trained),
                               datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC"))
        timing = f"queue;dur={wait_s * 1e3:.1f}, plan;dur={plan_s * 1e3:.1f}"
        return _json_response(doc, headers={"Server-Timing": timing})

    # -- the page

    async def page(self) -> str:
        """The HTML of ``GET /``: the latest plan in the interactive view (rendered once per plan)."""
        latest = self._latest
        if latest is None:
            return _EMPTY_PAGE
        if self._page is None or self._page[0] != latest.number:
            self._page = (latest.number, await run_in_threadpool(_render_page, latest))
        return self._page[1]

    # -- health

    def ready_document(self) -> dict[str, Any]:
        """The body of ``GET /health/ready`` when ready."""
        planner = self.ready_planner()
        s = self.settings
        return {
            "ready": True,
            "planner": repr(planner),
            "trained": bool(getattr(planner, "trained", True)),
            "weights": str(getattr(planner, "source", "")),
            "queue": {"capacity": self.queue.capacity, "in_use": self.queue.in_use},
            "limits": {"max_body_bytes": s.max_body_bytes, "max_points": s.max_points,
                       "max_pixels": s.max_pixels, "timeout_s": s.timeout_s,
                       "read_timeout_s": s.read_timeout_s},
            "plans": self._plans,
        }


def _render_page(latest: _Latest) -> str:
    """The latest plan through :func:`pcfgrasp.visualization.save_html` (a temporary file, read back)."""
    import numpy as np

    from pcfgrasp.inference.planner import UNTRAINED_NOTE
    from pcfgrasp.visualization import display_transform, save_html

    r = latest.result
    if latest.scene:
        parts = [r.results[o] for o in r.object_ids]
        arrays = r.arrays()
        order = np.argsort(-arrays["final_scores"], kind="stable")
        points = np.concatenate([p.points for p in parts]) if parts else np.zeros((0, 3))
        comps = [p.completion for p in parts if p.completion is not None]
        completion = np.concatenate(comps) if comps else None
        poses, openings = arrays["poses"][order], arrays["openings"][order]
        scores, final = arrays["scores"][order], arrays["final_scores"][order]
        what = f"scene of {len(parts)} objects ({', '.join(str(o) for o in r.object_ids)})"
    else:
        points, completion, poses, openings = r.points, r.completion, r.poses, r.openings
        scores, final = r.scores, r.final_scores
        what = f"{latest.kind} input"
    notes = [f"plan {latest.number} of this server, {latest.when}: {len(poses)} grasps, {what}; "
             "reload for the latest"]
    if not latest.trained:
        notes.append(UNTRAINED_NOTE)
    with tempfile.TemporaryDirectory(prefix="pcfgrasp-page-") as tmp:
        path = save_html(Path(tmp) / "latest.html", points, poses, openings, scores, completion,
                         display_transform(r.T_robot_camera), top=max(len(poses), 1),
                         title="pcfgrasp serve: latest plan", notes=notes, final_scores=final)
        return path.read_text(encoding="utf-8")


_EMPTY_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>pcfgrasp serve</title></head>
<body style="font-family: sans-serif; margin: 14px">
<h1 style="font-size: 17px">pcfgrasp serve: no plan yet</h1>
<p id="empty">POST a request to <code>/v1/plan</code> (depth + K + mask) or <code>/v1/plan/points</code>,
then reload this page to see its grasps.</p>
</body></html>
"""


class _Instrument:
    """ASGI middleware: counts every request by endpoint and status and times it."""

    def __init__(self, app: ASGIApp, metrics: ServiceMetrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        endpoint = self.metrics.endpoint(scope["path"])
        start = time.perf_counter()
        status = ["disconnected"]

        async def send_status(message: Message) -> None:
            if message["type"] == "http.response.start":
                status[0] = str(message["status"])
            await send(message)

        try:
            await self.app(scope, receive, send_status)
        except Exception:
            status[0] = "500"
            raise
        finally:
            state = scope.get("state") or {}
            label = "disconnected" if state.get("client_gone") else status[0]
            self.metrics.requests.labels(endpoint, label).inc()
            self.metrics.latency.labels(endpoint).observe(time.perf_counter() - start)


def create_app(
    settings: ServiceSettings,
    loader: Callable[[], Any],
    *,
    on_ready: Callable[[Any], None] | None = None,
    on_load_error: Callable[[BaseException], None] | None = None,
) -> FastAPI:
    """The FastAPI application of the grasp service (module docstring).

    The planner is loaded by ``loader`` on the planning thread when the application starts (its lifespan),
    so ``/health/live`` answers at once and ``/health/ready`` once the weights are in memory.

    Args:
        settings: address, token, limits and queue size (:class:`~pcfgrasp.service.settings.ServiceSettings`).
        loader: ``loader() -> planner`` (see :class:`GraspService`), e.g. ``functools.partial(load_planner,
            "default", None, False, config)``.
        on_ready: called with the planner once it is loaded.
        on_load_error: called with the exception when loading fails (``pcfgrasp serve`` then exits).

    Returns:
        The application; ``app.state.service`` is its :class:`GraspService`.
    """
    service = GraspService(settings, loader, on_ready, on_load_error)

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        task = asyncio.create_task(service.load())
        try:
            yield
        finally:
            service.queue.shutdown()
            if not task.done():
                task.cancel()

    app = FastAPI(title="pcfgrasp grasp service", docs_url=None, redoc_url=None, openapi_url=None,
                  lifespan=lifespan)
    app.state.service = service
    app.add_middleware(_Instrument, metrics=service.metrics)

    @app.exception_handler(ServiceError)
    async def _service_error(request: Request, exc: ServiceError) -> Response:
        service.metrics.rejections.labels(exc.reason).inc()
        return _json_response(exc.body(), exc.status, exc.headers)

    @app.exception_handler(ClientGone)
    async def _client_gone(request: Request, exc: ClientGone) -> Response:
        request.scope.setdefault("state", {})["client_gone"] = True
        service.metrics.rejections.labels("client_disconnected").inc()
        return Response(status_code=400)  # nobody reads it: the connection is gone

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException) -> Response:
        return _json_response({"error": one_line(f"{exc.detail}: {request.method} {request.url.path}")},
                              exc.status_code, dict(exc.headers or {}))

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError) -> Response:
        service.metrics.rejections.labels("bad_input").inc()
        return _json_response({"error": one_line(f"bad request: {exc.errors()}")}, 400)

    @app.exception_handler(Exception)
    async def _internal_error(request: Request, exc: Exception) -> Response:
        logger.error("pcfgrasp serve: %s %s failed: %s: %s", request.method, request.url.path,
                     type(exc).__name__, one_line(exc), exc_info=exc)
        return _json_response({"error": one_line(f"internal error: {type(exc).__name__}: {exc}")}, 500)

    @app.get("/health/live")
    async def live() -> Response:
        return _json_response({"live": True})

    @app.get("/health/ready")
    async def ready() -> Response:
        try:
            return _json_response(service.ready_document())
        except NotReady as exc:  # an answer to a probe, not a refused request: not counted as a rejection
            return _json_response({**exc.body(), "ready": False}, exc.status, exc.headers)

    @app.get("/metrics")
    async def metrics(request: Request) -> Response:
        service.authorize(request)
        body, content_type = service.metrics.render()
        return Response(body, headers={"Content-Type": content_type})

    @app.post("/v1/plan")
    async def plan_depth(request: Request) -> Response:
        return await service.plan(request, "depth")

    @app.post("/v1/plan/points")
    async def plan_points(request: Request) -> Response:
        return await service.plan(request, "points")

    if settings.page:
        @app.get("/")
        async def page(request: Request) -> Response:
            service.authorize(request)
            return HTMLResponse(await service.page())

    return app

