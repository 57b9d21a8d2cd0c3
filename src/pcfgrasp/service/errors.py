"""The service's refusals: an HTTP status, a one-line message and a reason label for the metrics.

Every error the service answers is ``{"error": "<one line>"}`` (plus ``retry_after_s`` for the refusals
that may be retried) with a 4xx or 5xx status; the message names the field, option or limit at fault.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = [
    "BadInput",
    "Busy",
    "ClientGone",
    "NotReady",
    "PlanTimeout",
    "ReadTimeout",
    "ServiceError",
    "TooLarge",
    "Unauthorized",
    "UnsupportedMediaType",
    "one_line",
]


def one_line(text: object) -> str:
    """``text`` as a single line: every run of whitespace (newlines too) becomes one space."""
    return " ".join(str(text).split())


class ServiceError(Exception):
    """A request the service refuses or cannot answer with grasps.

    Attributes:
        status: the HTTP status code.
        message: one line naming what is wrong and what was expected.
        reason: the ``reason`` label of the ``pcfgrasp_rejections_total`` metric.
        headers: extra response headers (``Retry-After``, ``WWW-Authenticate``).
        retry_after_s: seconds after which a retry may succeed (busy, not ready), or ``None``.
    """

    status: int = 500
    reason: str = "error"

    def __init__(self, message: str, *, headers: Mapping[str, str] | None = None,
                 retry_after_s: float | None = None) -> None:
        self.message = one_line(message)
        super().__init__(self.message)
        self.headers = dict(headers or {})
        self.retry_after_s = retry_after_s
        if retry_after_s is not None:
            # Retry-After carries whole seconds (RFC 9110); the JSON body has the finer estimate.
            self.headers.setdefault("Retry-After", str(max(1, int(-(-retry_after_s // 1)))))

    def body(self) -> dict[str, Any]:
        """The JSON body of the answer: ``{"error": message}`` (+ ``retry_after_s``)."""
        out: dict[str, Any] = {"error": self.message}
        if self.retry_after_s is not None:
            out["retry_after_s"] = round(float(self.retry_after_s), 3)
        return out


class BadInput(ServiceError):
    """400: a body, field or option that cannot be used (the planner's own input errors too)."""

    status = 400
    reason = "bad_input"


class Unauthorized(ServiceError):
    """401: a missing or wrong bearer token."""

    status = 401
    reason = "unauthorized"

    def __init__(self, message: str) -> None:
        super().__init__(message, headers={"WWW-Authenticate": 'Bearer realm="pcfgrasp"'})


class ReadTimeout(ServiceError):
    """408: the body did not arrive within the read time limit (a slow or stalled client)."""

    status = 408
    reason = "read_timeout"

    def __init__(self, message: str) -> None:
        super().__init__(message, headers={"Connection": "close"})


class TooLarge(ServiceError):
    """413: a body over the size limit, or more points / pixels than the service plans."""

    status = 413
    reason = "too_large"

    def __init__(self, message: str) -> None:
        super().__init__(message, headers={"Connection": "close"})


class UnsupportedMediaType(ServiceError):
    """415: a body that is neither NPZ, JSON nor multipart."""

    status = 415
    reason = "unsupported_media_type"


class Busy(ServiceError):
    """503: the queue is full (or the service is shutting down); retry after ``retry_after_s``."""

    status = 503
    reason = "busy"


class NotReady(ServiceError):
    """503: the planner is not loaded (yet, or it failed to load)."""

    status = 503
    reason = "not_ready"


class PlanTimeout(ServiceError):
    """504: no result within the per-request time limit (waiting in the queue included)."""

    status = 504
    reason = "timeout"


class ClientGone(Exception):
    """The client closed the connection before its request was read; nobody is left to answer."""
