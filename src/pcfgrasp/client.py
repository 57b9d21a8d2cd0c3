"""A small client of the grasp service (``pcfgrasp serve``): :class:`GraspClient`.

It needs NumPy and the standard library only (``urllib``; no torch, no web framework), so a robot stack
can call a planner that runs in another environment or on another computer::

    from pcfgrasp.client import GraspClient

    client = GraspClient("http://127.0.0.1:8765", token=None, timeout=30.0, retries=3)
    plan = client.plan(depth=depth, K=K, mask=mask, depth_scale=0.001, T_robot_camera=T_robot_camera)
    plan.poses, plan.openings, plan.final_scores, plan.poses_robot      # best grasp first

The arrays travel as an NPZ body (``np.savez``; the server reads it with ``allow_pickle=False``). The
answer is the document ``pcfgrasp predict`` writes to ``grasps.json``; :class:`RemotePlan` holds it as
arrays with the field names of :class:`~pcfgrasp.inference.result.PlanResult` (``poses``, ``widths``,
``openings``, ``scores``, ``final_scores``, ``contacts``, ``poses_robot``, ``T_robot_camera``, ``timings``,
``info``) and, in scene mode, ``object_ids``.

Retries: a "busy" answer (503, the server's queue is full) is retried after the server's ``retry_after_s``
estimate, and a connection that is refused, reset or closed before the answer (a restarting server) after
a growing back-off, up to ``retries`` times; planning has no side effects, so a retried request is safe.
A request that times out is not retried. Every other refusal raises at once: :class:`RejectedError` (4xx,
also a ``ValueError``), :class:`AuthError` (401); :class:`BusyError` and :class:`UnavailableError` when the
retries are used up. Frames and units: OpenCV camera frame, robot base frame, metres.
"""

from __future__ import annotations

import http.client
import io
import json
import random
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pcfgrasp.errors import PcfgraspError

__all__ = [
    "AuthError",
    "BusyError",
    "GraspClient",
    "RejectedError",
    "RemotePlan",
    "ServiceError",
    "UnavailableError",
]


class ServiceError(PcfgraspError):
    """The grasp service did not answer with grasps.

    Attributes:
        status: the HTTP status (``None`` when no answer came).
        message: the server's one-line ``error`` (or what went wrong on the way).
    """

    def __init__(self, message: str, status: int | None = None) -> None:
        super().__init__(message if status is None else f"{status}: {message}")
        self.status = status
        self.message = message


class RejectedError(ServiceError, ValueError):
    """A 4xx answer: the request's input or options cannot be used (the message names them)."""


class AuthError(ServiceError):
    """401: a missing or wrong bearer token."""


class BusyError(ServiceError):
    """503 "busy" after every retry: the server's queue stayed full (or it is shutting down)."""


class UnavailableError(ServiceError):
    """No answer: connection refused / reset after every retry, a timeout, or a 5xx answer."""


@dataclass
class RemotePlan:
    """Planned grasps from the service, best first (the ``PlanResult`` field names; scene mode grouped by
    object id, best first within each object).

    Attributes:
        poses: (M, 4, 4) gripper poses in the camera frame (ACRONYM Panda gripper frame), metres.
        widths: (M,) predicted contact widths, metres.
        openings: (M,) commanded finger openings, metres.
        scores: (M,) network scores.
        final_scores: (M,) scores after the score filter.
        contacts: (M, 3) contact points, camera frame.
        poses_robot: (M, 4, 4) the poses in the robot base frame, or ``None`` without ``T_robot_camera``.
        tcp_robot: (M, 4, 4) Franka's tool centre point (``panda_hand_tcp``) at each grasp, robot base
            frame: the pose to command a Franka controller with its default hand TCP (``None`` without
            ``T_robot_camera``).
        pregrasp_tcp_robot: (M, 4, 4) the same TCP at the pre-grasp, ``pregrasp_offset`` back along the
            approach (move there first, open to ``openings``, then straight to ``tcp_robot``).
        pregrasp_offset: that distance, metres (the planner's ``pregrasp_offset``).
        T_robot_camera: (4, 4) the camera pose in the robot base frame, or ``None``.
        object_ids: (M,) int64 object id per grasp in scene mode, else ``None``.
        timings: the planner's milliseconds per stage (``metadata.timings_ms``).
        info: the rest of the document's ``metadata`` (counts, ``config``, ``untrained``, ...).
        document: the whole JSON document, as ``pcfgrasp predict`` writes it to ``grasps.json``.
    """

    poses: np.ndarray
    widths: np.ndarray
    openings: np.ndarray
    scores: np.ndarray
    final_scores: np.ndarray
    contacts: np.ndarray
    poses_robot: np.ndarray | None = None
    T_robot_camera: np.ndarray | None = None
    object_ids: np.ndarray | None = None
    tcp_robot: np.ndarray | None = None
    pregrasp_tcp_robot: np.ndarray | None = None
    pregrasp_offset: float = 0.1
    timings: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    document: dict[str, Any] = field(default_factory=dict, repr=False)

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def best(self) -> np.ndarray | None:
        """(4, 4) the first grasp's camera-frame pose, or ``None`` when there is none."""
        return self.poses[0] if len(self.poses) else None

    @property
    def approaches(self) -> np.ndarray:
        """(M, 3) unit approach directions (the poses' z columns), camera frame."""
        return self.poses[:, :3, 2]

    @classmethod
    def from_document(cls, doc: Mapping[str, Any]) -> RemotePlan:
        """Read a ``pcfgrasp-grasps`` JSON document (the service's answer, or a ``grasps.json`` file).

        Raises:
            ValueError: not such a document.
        """
        try:
            if doc.get("format") != "pcfgrasp-grasps":
                raise KeyError("format")
            grasps = doc["grasps"]
            m = len(grasps)

            def col(key: str, shape: tuple[int, ...]) -> np.ndarray:
                return np.array([g[key] for g in grasps], dtype=np.float64).reshape((m, *shape))

            def pose(frame: str) -> np.ndarray:
                return np.array([g[frame]["pose"] for g in grasps], dtype=np.float64).reshape(m, 4, 4)

            T = doc.get("T_robot_camera")
            tcp = T is not None and (m == 0 or "robot_tcp" in grasps[0])
            meta = dict(doc.get("metadata") or {})
            return cls(
                poses=pose("camera"),
                widths=col("width", ()),
                openings=col("opening", ()),
                scores=col("score", ()),
                final_scores=col("final_score", ()),
                contacts=col("contact", (3,)) if m and "contact" in grasps[0] else np.zeros((m, 3)),
                poses_robot=None if T is None else pose("robot"),
                T_robot_camera=None if T is None else np.array(T, dtype=np.float64),
                object_ids=np.array([g["object_id"] for g in grasps], dtype=np.int64)
                if (m and "object_id" in grasps[0]) or "objects" in doc else None,
                timings=dict(meta.pop("timings_ms", {}) or {}),
                info=meta,
                document=dict(doc),
                # documents written before 2026-12-25 have no TCP entries
                tcp_robot=pose("robot_tcp") if tcp else None,
                pregrasp_tcp_robot=pose("robot_pregrasp_tcp") if tcp else None,
                pregrasp_offset=float(doc.get("pregrasp_offset", 0.1)),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"document: not a pcfgrasp-grasps document ({type(exc).__name__}: {exc})") \
                from None

    def of_object(self, object_id: int) -> RemotePlan:
        """The grasps of one object of a scene plan (best first).

        Raises:
            ValueError: not a scene plan.
        """
        if self.object_ids is None:
            raise ValueError("object_id: this is not a scene plan (no object ids)")
        keep = self.object_ids == int(object_id)

        def sub(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[keep]

        return RemotePlan(self.poses[keep], self.widths[keep], self.openings[keep], self.scores[keep],
                          self.final_scores[keep], self.contacts[keep], sub(self.poses_robot),
                          self.T_robot_camera, self.object_ids[keep], self.timings, self.info, self.document,
                          sub(self.tcp_robot), sub(self.pregrasp_tcp_robot), self.pregrasp_offset)


def _npz(arrays: Mapping[str, Any]) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items() if v is not None})
    return buf.getvalue()


def _option(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (tuple, list, np.ndarray)):
        return ",".join(str(float(v)) for v in value)
    return str(value)


_CONNECTION_ERRORS = (ConnectionError, http.client.RemoteDisconnected, http.client.IncompleteRead,
                      http.client.BadStatusLine)


class GraspClient:
    """A client of one grasp service.

    Args:
        url: the service's address, e.g. ``http://127.0.0.1:8765``.
        token: the bearer token (``pcfgrasp serve --token-file``), or ``None``. Never printed.
        timeout: seconds to wait for an answer (connecting, sending and planning together); the server has
            its own limit (``--timeout-s``, 30 s by default).
        retries: how many times a "busy" answer or a refused / reset connection is retried.
        backoff_s: the first wait before retrying a failed connection (doubles per retry, at most
            ``max_wait_s``).
        max_wait_s: the longest single wait between retries (a busy server's ``retry_after_s`` included).

    Attributes:
        counts: what the client saw since it was made: ``requests``, ``busy`` (503 answers),
            ``connection_errors`` (refused / reset), ``retries``.
    """

    def __init__(
        self,
        url: str = "http://127.0.0.1:8765",
        token: str | None = None,
        timeout: float = 60.0,
        retries: int = 3,
        backoff_s: float = 0.2,
        max_wait_s: float = 5.0,
    ) -> None:
        parts = urllib.parse.urlsplit(url)
        if parts.scheme not in ("http", "https") or not parts.netloc:
            raise ValueError(f"url: expected http://host:port, got {url!r}")
        if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
            raise ValueError(f"retries: expected a non-negative integer, got {retries!r}")
        for name, value in (("timeout", timeout), ("backoff_s", backoff_s), ("max_wait_s", max_wait_s)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise ValueError(f"{name}: expected a positive number of seconds, got {value!r}")
        if token is not None and (not isinstance(token, str) or not token.strip()):
            raise ValueError("token: expected a non-empty string or None")
        self.url = url.rstrip("/")
        self._token = None if token is None else token.strip()
        self.timeout = float(timeout)
        self.retries = retries
        self.backoff_s = float(backoff_s)
        self.max_wait_s = float(max_wait_s)
        self.counts = {"requests": 0, "busy": 0, "connection_errors": 0, "retries": 0}
        self._max_body: int | None = None  # the server's body limit, asked for once when needed
        self._max_body_known = False
        # a loopback or LAN service: no proxy from the environment in between
        self._opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))

    def __repr__(self) -> str:
        return f"GraspClient({self.url!r}, token={'set' if self._token else None}, retries={self.retries})"

    # -- plans

    def plan(
        self,
        depth: np.ndarray,
        K: Any,
        mask: np.ndarray | None = None,
        *,
        segmap: np.ndarray | None = None,
        segment_id: int | None = None,
        T_robot_camera: np.ndarray | None = None,
        depth_scale: float | None = None,
        object_ids: Any = None,
        scene_points: np.ndarray | None = None,
        **options: Any,
    ) -> RemotePlan:
        """Plan grasps from a depth image (``POST /v1/plan``).

        Args:
            depth: (H, W) depth image: float metres, or integer units with ``depth_scale``.
            K: (3, 3) camera matrix (or anything with a ``K`` attribute, e.g.
                :class:`~pcfgrasp.camera.Intrinsics`).
            mask: (H, W) boolean mask of the target's pixels.
            segmap: (H, W) integer labels instead of ``mask``: with ``segment_id`` the target; without it
                (or with ``object_ids``) scene mode, every object planned against the whole scene.
            segment_id: the target's label in ``segmap``.
            T_robot_camera: (4, 4) camera pose in the robot base frame (enables the score filter and
                ``poses_robot``).
            depth_scale: metres per depth unit (0.001 for millimetres); required for integer depth.
            object_ids: scene mode: ``"all"`` or the labels to plan.
            scene_points: (P, 3) camera-frame cloud for the collision filter instead of the depth image.
            **options: planner options of this request: ``max_grasps``, ``opening``, ``collision``,
                ``collision_hand``, ``score_threshold``, ``min_distance``, ``score_filter``,
                ``closing_min_points``, ``completion_collision_min_points``, ``support_plane``,
                ``reachability``, ``pregrasp_offset``, ``robot_base_xy``.

        Returns:
            A :class:`RemotePlan`, best grasp first.
        """
        arrays = {"depth": depth, "K": getattr(K, "K", K), "mask": mask, "segmap": segmap,
                  "segment_id": segment_id, "T_robot_camera": T_robot_camera, "depth_scale": depth_scale,
                  "object_ids": object_ids, "scene_points": scene_points}
        return self._plan("/v1/plan", arrays, options)

    def plan_points(
        self,
        points: np.ndarray,
        *,
        point_labels: np.ndarray | None = None,
        segment_id: int | None = None,
        T_robot_camera: np.ndarray | None = None,
        object_ids: Any = None,
        scene_points: np.ndarray | None = None,
        **options: Any,
    ) -> RemotePlan:
        """Plan grasps from object points (``POST /v1/plan/points``).

        Args:
            points: (N, 3) object points in the camera frame, metres; with ``point_labels`` a labelled
                scene.
            point_labels: (N,) integer label per point: with ``segment_id`` the target, without it (or with
                ``object_ids``) scene mode.
            segment_id: the target's label.
            T_robot_camera: (4, 4) camera pose in the robot base frame.
            object_ids: scene mode: ``"all"`` or the labels to plan.
            scene_points: (P, 3) camera-frame cloud for the collision filter (default the points).
            **options: planner options (see :meth:`plan`).

        Returns:
            A :class:`RemotePlan`, best grasp first.
        """
        arrays = {"points": points, "point_labels": point_labels, "segment_id": segment_id,
                  "T_robot_camera": T_robot_camera, "object_ids": object_ids, "scene_points": scene_points}
        return self._plan("/v1/plan/points", arrays, options)

    def _plan(self, path: str, arrays: Mapping[str, Any], options: Mapping[str, Any]) -> RemotePlan:
        query = urllib.parse.urlencode({k: _option(v) for k, v in options.items() if v is not None})
        _, body = self.request("POST", path + (f"?{query}" if query else ""), _npz(arrays),
                               "application/x-npz")
        try:
            return RemotePlan.from_document(json.loads(body))
        except ValueError as exc:
            raise UnavailableError(f"the answer is not a grasp document ({exc})") from None

    # -- health

    def health(self) -> dict[str, Any]:
        """``GET /health/ready``: ``{"ready": bool, ...}`` (the planner, queue and limits once ready; the
        reason while not ready). A server that cannot be reached raises :class:`UnavailableError`."""
        status, body = self.request("GET", "/health/ready", retry=False, accept=(200, 503))
        try:
            doc = json.loads(body)
        except ValueError:
            raise UnavailableError(f"/health/ready: not a JSON answer ({body[:80]!r})", status) from None
        doc.setdefault("ready", status == 200)
        return doc

    def wait_ready(self, timeout: float = 60.0, interval: float = 0.1) -> dict[str, Any]:
        """Poll :meth:`health` until the service is ready (a restarting server included).

        Raises:
            UnavailableError: not ready within ``timeout`` seconds.
        """
        end = time.monotonic() + timeout
        last: Any = None
        while True:
            try:
                doc = self.health()
                if doc.get("ready"):
                    return doc
                last = doc.get("error")
            except UnavailableError as exc:
                last = exc.message
            if time.monotonic() >= end:
                raise UnavailableError(f"not ready within {timeout:g} s ({last})")
            time.sleep(interval)

    # -- HTTP

    def request(
        self,
        method: str,
        path: str,
        body: bytes | None = None,
        content_type: str | None = None,
        *,
        retry: bool = True,
        accept: tuple[int, ...] = (200,),
    ) -> tuple[int, bytes]:
        """One HTTP request with the token, the timeout and the retries; ``(status, body)`` of an accepted
        answer.

        Raises:
            RejectedError, AuthError, BusyError, UnavailableError: see the module docstring.
        """
        headers = {"Accept": "application/json"}
        if content_type is not None:
            headers["Content-Type"] = content_type
        if self._token is not None:
            headers["Authorization"] = f"Bearer {self._token}"
        attempt = 0
        wait = self.backoff_s
        while True:
            self.counts["requests"] += 1
            req = urllib.request.Request(self.url + path, data=body, headers=headers, method=method)
            try:
                with self._opener.open(req, timeout=self.timeout) as resp:
                    return resp.status, resp.read()
            except urllib.error.HTTPError as exc:
                status, data = exc.code, exc.read()
                if status in accept:
                    return status, data
                message, retry_after = _error_of(data, exc.headers)
                if status == 503:
                    self.counts["busy"] += 1
                    if retry and attempt < self.retries:
                        attempt += 1
                        self.counts["retries"] += 1
                        pause = retry_after if retry_after is not None else wait
                        time.sleep(min(pause, self.max_wait_s) * random.uniform(1.0, 1.25))
                        continue
                    raise BusyError(message, status) from None
                if status == 401:
                    raise AuthError(message, status) from None
                if 400 <= status < 500:
                    raise RejectedError(message, status) from None
                raise UnavailableError(message, status) from None
            except TimeoutError:
                raise UnavailableError(f"{method} {path}: no answer within {self.timeout:g} s") from None
            except (urllib.error.URLError, *_CONNECTION_ERRORS) as exc:
                reason = getattr(exc, "reason", exc)
                if isinstance(reason, TimeoutError):
                    raise UnavailableError(f"{method} {path}: no answer within {self.timeout:g} s") from None
                self.counts["connection_errors"] += 1
                if body is not None and len(body) > _LARGE and self._over_limit(len(body)):
                    # the server refused the body by its Content-Length and closed while it was being sent
                    raise RejectedError(f"body: {len(body)} bytes exceed the server's limit of "
                                        f"{self._over_limit(len(body))} bytes (--max-body-mb)", 413) from None
                if retry and attempt < self.retries:
                    attempt += 1
                    self.counts["retries"] += 1
                    time.sleep(wait)
                    wait = min(2 * wait, self.max_wait_s)
                    continue
                raise UnavailableError(f"{method} {self.url}{path}: {type(reason).__name__}: {reason}") \
                    from None

    def _over_limit(self, size: int) -> int | None:
        """The server's body limit if ``size`` bytes exceed it (asked once), else ``None``."""
        if not self._max_body_known:
            try:
                self._max_body = int(self.health().get("limits", {}).get("max_body_bytes", 0)) or None
            except (ServiceError, TypeError, ValueError, AttributeError):
                return None
            self._max_body_known = True
        return self._max_body if self._max_body is not None and size > self._max_body else None


#: Bodies above this size that meet a closed connection are checked against the server's limit.
_LARGE = 2**20


def _error_of(data: bytes, headers: Any) -> tuple[str, float | None]:
    """The one-line ``error`` of a refusal and its retry delay (the body's ``retry_after_s``, else the
    ``Retry-After`` header), in seconds."""
    message = data.decode("utf-8", "replace").strip()[:500]
    retry_after: float | None = None
    try:
        doc = json.loads(data)
        if isinstance(doc, dict):
            message = str(doc.get("error", message))
            if isinstance(doc.get("retry_after_s"), (int, float)):
                retry_after = float(doc["retry_after_s"])
    except ValueError:
        pass
    if retry_after is None and headers is not None and headers.get("Retry-After", "").strip().isdigit():
        retry_after = float(headers["Retry-After"])
    return message or "(no message)", retry_after
