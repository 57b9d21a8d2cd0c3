"""``pcfgrasp serve``: the grasp planner as an HTTP service for robot stacks (FastAPI on uvicorn).

One process loads the planner once and plans one request at a time in a single worker thread, behind a
bounded queue; a full queue answers ``503`` with ``Retry-After`` instead of growing the latency without
bound. The modules, bottom to top:

- :mod:`pcfgrasp.service.errors`    :class:`~pcfgrasp.service.errors.ServiceError`, an HTTP status with a
  one-line message, and its kinds (busy, too large, unauthorized, ...)
- :mod:`pcfgrasp.service.settings`  :class:`~pcfgrasp.service.settings.ServiceSettings`: address, token,
  body / point / pixel limits, time limits, queue size
- :mod:`pcfgrasp.service.decode`    request bodies (NPZ without pickle, JSON, multipart PNG + JSON) to an
  :class:`~pcfgrasp.observation.Observation`, and the per-request planner options
- :mod:`pcfgrasp.service.queue`     :class:`~pcfgrasp.service.queue.PlanQueue`, the bounded queue in front
  of the single planning thread
- :mod:`pcfgrasp.service.metrics`   :class:`~pcfgrasp.service.metrics.ServiceMetrics`, the Prometheus
  counters, histograms and gauges
- :mod:`pcfgrasp.service.app`       :func:`~pcfgrasp.service.app.create_app`, the FastAPI application
- :mod:`pcfgrasp.service.server`    :func:`~pcfgrasp.service.server.run_server` on uvicorn, with the
  draining shutdown
- :mod:`pcfgrasp.service.cli`       ``pcfgrasp serve`` (registered by :mod:`pcfgrasp.cli`)

The endpoints, formats and security defaults are documented in ``docs/service.md``; the client is
:mod:`pcfgrasp.client`. FastAPI, uvicorn, python-multipart and prometheus-client come with the ``serve``
extra (``pip install "pcfgrasp[serve]"``); this ``__init__`` imports nothing.
"""
