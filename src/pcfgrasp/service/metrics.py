"""The service's Prometheus metrics (``GET /metrics``), in a registry of their own per application.

=====================================  ==========  ====================================================
metric                                 type        labels / meaning
=====================================  ==========  ====================================================
``pcfgrasp_requests_total``            counter     ``endpoint``, ``status``: answered requests
                                                   (``status="disconnected"``: the client left first)
``pcfgrasp_request_seconds``           histogram   ``endpoint``: arrival to answer
``pcfgrasp_plan_seconds``              histogram   time on the planning thread per plan
``pcfgrasp_queue_wait_seconds``        histogram   time a plan waited for the planning thread
``pcfgrasp_queue_length``              gauge       slots in use (requests being read, waiting, planning)
``pcfgrasp_queue_capacity``            gauge       ``queue_size + 1``
``pcfgrasp_rejections_total``          counter     ``reason``: busy, too_large, bad_input, unauthorized,
                                                   read_timeout, timeout, not_ready, ...
``pcfgrasp_ready``                     gauge       1 once the planner is loaded
``process_*``                          gauges      resident memory, CPU seconds, open files (Linux)
=====================================  ==========  ====================================================
"""

from __future__ import annotations

from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    ProcessCollector,
    generate_latest,
)

__all__ = ["ENDPOINTS", "ServiceMetrics"]

#: The endpoint labels (anything else is counted as ``other``, so that the label set stays bounded).
ENDPOINTS: tuple[str, ...] = (
    "/", "/health/live", "/health/ready", "/metrics", "/v1/plan", "/v1/plan/points",
)

_LATENCY_BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0)


class ServiceMetrics:
    """The counters, histograms and gauges of one service application (module docstring).

    Args:
        capacity: the queue's capacity (``queue_size + 1``).
    """

    def __init__(self, capacity: int) -> None:
        r = self.registry = CollectorRegistry()
        ProcessCollector(registry=r)
        self.requests = Counter("pcfgrasp_requests", "HTTP requests answered, by endpoint and status",
                                ["endpoint", "status"], registry=r)
        self.latency = Histogram("pcfgrasp_request_seconds", "Request latency from arrival to answer",
                                 ["endpoint"], buckets=_LATENCY_BUCKETS, registry=r)
        self.plan_seconds = Histogram("pcfgrasp_plan_seconds", "Time on the planning thread per plan",
                                      buckets=_LATENCY_BUCKETS, registry=r)
        self.queue_wait = Histogram("pcfgrasp_queue_wait_seconds", "Time a plan waited for the planning "
                                    "thread", buckets=_LATENCY_BUCKETS, registry=r)
        self.queue_length = Gauge("pcfgrasp_queue_length", "Queue slots in use (requests being read, "
                                  "waiting or planning)", registry=r)
        self.queue_capacity = Gauge("pcfgrasp_queue_capacity", "Queue slots (queue size + 1 planning)",
                                    registry=r)
        self.rejections = Counter("pcfgrasp_rejections", "Refused requests by reason", ["reason"],
                                  registry=r)
        self.ready = Gauge("pcfgrasp_ready", "1 once the planner is loaded", registry=r)
        self.queue_capacity.set(capacity)

    @staticmethod
    def endpoint(path: str) -> str:
        """The ``endpoint`` label of a request path."""
        return path if path in ENDPOINTS else "other"

    def render(self) -> tuple[bytes, str]:
        """``(body, content type)`` of the Prometheus text exposition."""
        return generate_latest(self.registry), CONTENT_TYPE_LATEST
