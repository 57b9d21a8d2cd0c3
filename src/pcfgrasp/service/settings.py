"""Settings of the grasp service (:class:`ServiceSettings`), validated on construction."""

from __future__ import annotations

import ipaddress
import math
import os
import stat
from dataclasses import dataclass, field
from pathlib import Path

from pcfgrasp.errors import InputError
from pcfgrasp.validation import check_int

__all__ = ["ServiceSettings", "is_loopback", "read_token_file"]

MiB: int = 2**20


@dataclass(frozen=True)
class ServiceSettings:
    """How the service listens, whom it serves and how much it accepts.

    Attributes:
        host: the address to bind; the default ``127.0.0.1`` serves this computer only.
        port: the TCP port.
        token: the bearer token every request but the health checks must carry, or ``None`` (no token).
            Kept out of ``repr`` and never logged.
        max_body_bytes: the largest request body; a larger ``Content-Length`` is refused before reading,
            and a body without one (or with a wrong one) is counted while it is read (413).
        max_decoded_bytes: the largest total size of the arrays of one request once decompressed (an NPZ
            may be compressed): a zip bomb is refused from the archive's directory, before inflating (413).
        max_points: the most points (``points``, ``scene_points``) in one request (413); the planner
            itself subsamples clouds above 50,000 points.
        max_pixels: the most pixels of one depth / mask / label image (413).
        timeout_s: the time limit of one plan request from its arrival to its answer, queue wait
            included (504). A plan that has started runs to its end in the worker; its answer is dropped.
        read_timeout_s: the time limit for receiving a request body (408): a stalled or very slow client
            does not hold a queue slot for longer.
        queue_size: how many plan requests may wait while one plans; one more is refused with 503 and a
            ``Retry-After`` estimate. A waiting request holds its slot while its body is read and decoded.
        max_connections: uvicorn's limit on concurrent connections and tasks (503 beyond it).
        page: serve the page of the latest plan at ``/``.
    """

    host: str = "127.0.0.1"
    port: int = 8765
    token: str | None = field(default=None, repr=False)
    max_body_bytes: int = 64 * MiB
    max_decoded_bytes: int = 256 * MiB
    max_points: int = 2_000_000
    max_pixels: int = 4096 * 4096
    timeout_s: float = 30.0
    read_timeout_s: float = 10.0
    queue_size: int = 8
    max_connections: int = 64
    page: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.host, str) or not self.host:
            raise ValueError(f"host: expected an address to bind, got {self.host!r}")
        check_int(self.port, "port", 0)
        if self.port > 65535:
            raise ValueError(f"port: expected 0-65535, got {self.port}")
        if self.token is not None and (not isinstance(self.token, str) or not self.token.strip()):
            raise ValueError("token: expected a non-empty string (or None for no token)")
        for name in ("max_body_bytes", "max_decoded_bytes", "max_points", "max_pixels", "max_connections"):
            check_int(getattr(self, name), name, 1)
        check_int(self.queue_size, "queue_size", 0)
        for name in ("timeout_s", "read_timeout_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value <= 0:
                raise ValueError(f"{name}: expected a positive number of seconds, got {value!r}")

    @property
    def url(self) -> str:
        """``http://host:port`` (IPv6 addresses in brackets)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}"


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``) reaches this computer only."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def read_token_file(path: str | Path, name: str = "--token-file") -> tuple[str, str | None]:
    """Read the bearer token: the file's text without surrounding whitespace.

    Args:
        path: the token file.
        name: the argument name used in messages.

    Returns:
        ``(token, warning)``: the warning (one line, without the token) when other users may read the
        file, else ``None``.

    Raises:
        FileNotFoundError: no such file.
        InputError: not a file, unreadable, empty, or a token with whitespace or control characters.
    """
    p = Path(path).expanduser()
    if not p.exists():
        raise FileNotFoundError(f"{name}: no such file: {p}")
    if not p.is_file():
        raise InputError(f"{name}: not a regular file: {p}")
    try:
        token = p.read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{name}: cannot read {p} ({type(exc).__name__})") from exc
    if not token:
        raise InputError(f"{name}: {p} is empty; expected the token on one line")
    if any(c.isspace() or not c.isprintable() for c in token):
        raise InputError(f"{name}: {p}: the token must be one word of printable characters")
    warning = None
    if os.name == "posix" and p.stat().st_mode & (stat.S_IRGRP | stat.S_IROTH):
        warning = f"{name}: {p} is readable by other users (chmod 600 it)"
    return token, warning
