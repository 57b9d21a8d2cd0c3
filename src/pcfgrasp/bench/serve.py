"""``pcfgrasp bench serve``: the grasp service's reliability, measured over loopback.

The benchmark starts ``pcfgrasp serve`` in a subprocess on a free loopback port (with a bearer token, the
shipped weights where they are installed, else random ones: ``--allow-untrained``; ``--random`` forces
random weights) and runs five phases, each a bounded loop that stops by itself:

- **load**: for 1, 2, 4, 8 and 16 concurrent clients (``--concurrency``; 16 is more than the default queue
  of 8 holds), ``--requests`` plans of the same object cloud, each client a
  :class:`~pcfgrasp.client.GraspClient` that retries "busy" answers: throughput,
  p50 / p99 latency (arrival to answer at the client, retries included), the server's busy refusals, and
  whether every request was answered (grasps, or a clear refusal) and every result is identical to the
  in-process planner's for the same input and settings.
- **faults**: disconnects mid-upload and mid-plan, truncated, oversized and chunked bodies, slow clients,
  missing and wrong tokens, malformed NPZ / PNG / JSON, NaN / inf arrays, wrong shapes, huge point counts,
  a zip bomb: the status and the one-line error of each, and whether the next valid request succeeds.
- **soak**: ``--soak`` sequential plans (2,000 by default); the server's resident memory after
  ``--warmup`` plans and at the end (Linux ``/proc``), and its growth.
- **restart**: the server killed with SIGKILL while a client with retries keeps planning, and started
  again: time from the new process's start to ready, the client's downtime, and its failures beyond the
  refused (retried) connections.
- **shutdown**: SIGTERM while four clients without retries plan: every request gets grasps or a refusal
  (503, or a refused connection), none is left without an answer, and the exit status.

Prints one table per phase (``--json PATH`` writes everything); nothing is asserted. The numbers depend on
the machine and what else runs on it.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pcfgrasp.bench import Column, format_table
from pcfgrasp.client import BusyError, GraspClient, RemotePlan, ServiceError, UnavailableError

__all__ = ["PHASES", "add_arguments", "run"]

PHASES: tuple[str, ...] = ("load", "faults", "soak", "restart", "shutdown")
_TOKEN = "bench-serve-token"
_MULTIPART = "multipart/form-data; boundary=bench"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``pcfgrasp bench serve``."""
    parser.add_argument("--phases", default=",".join(PHASES), help=f"comma-separated ({','.join(PHASES)})")
    parser.add_argument("--concurrency", default="1,2,4,8,16",
                        help="concurrent clients of the load levels (1,2,4,8,16: 16 overloads the default "
                             "queue)")
    parser.add_argument("--requests", type=int, default=48, help="plans per load level (48)")
    parser.add_argument("--soak", type=int, default=2000, help="sequential plans of the soak (2000)")
    parser.add_argument("--warmup", type=int, default=200,
                        help="soak plans before the memory baseline (200; at most a tenth of --soak)")
    parser.add_argument("--points", type=int, default=1500, help="points of the object cloud (1500)")
    parser.add_argument("--max-grasps", type=int, default=5, help="grasps per plan (5)")
    parser.add_argument("--threads", type=int, default=1, help="the server's torch threads (1)")
    parser.add_argument("--queue", type=int, default=8, help="the server's --queue (8, its default)")
    parser.add_argument("--retries", type=int, default=50, help="the load clients' retries on busy (50)")
    parser.add_argument("--read-timeout-s", type=float, default=2.0, help="the server's --read-timeout-s (2)")
    parser.add_argument("--max-body-mb", type=float, default=4.0, help="the server's --max-body-mb (4)")
    parser.add_argument("--max-points", type=int, default=200_000, help="the server's --max-points (200000)")
    parser.add_argument("--weights", default="default", help="shipped weights name (default)")
    parser.add_argument("--random", action="store_true",
                        help="random weights even where weights are installed")
    parser.add_argument("--startup-timeout", type=float, default=300.0,
                        help="seconds a server may take to become ready (300)")
    parser.add_argument("--json", default=None, help="also write the results to this JSON file")


# ------------------------------------------------------------------------------------------- plumbing


@dataclass
class _Server:
    proc: subprocess.Popen[bytes]
    port: int
    started: float

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _rss_kib(pid: int) -> int | None:
    """Resident memory of a process in KiB (Linux), else ``None``."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


class _Bench:
    """The server under test and the shared inputs."""

    def __init__(self, args: argparse.Namespace, workdir: Path) -> None:
        self.args = args
        self.workdir = workdir
        self.token_file = workdir / "token"
        self.token_file.write_text(_TOKEN + "\n")
        self.token_file.chmod(0o600)
        self.env = {**os.environ, "OMP_NUM_THREADS": str(max(1, args.threads))}
        if args.random:
            self.env["PCFGRASP_WEIGHTS_DIR"] = str(workdir / "no_weights")
        self.port = _free_port()
        self.server: _Server | None = None
        self.logs: list[Path] = []

    # -- the server

    def start(self) -> _Server:
        a = self.args
        log = self.workdir / f"server{len(self.logs)}.log"
        self.logs.append(log)
        cmd = [sys.executable, "-m", "pcfgrasp", "serve", "--port", str(self.port), "--token-file",
               str(self.token_file), "--weights", a.weights, "--allow-untrained", "--threads", str(a.threads),
               "--max-grasps", str(a.max_grasps), "--queue", str(a.queue), "--read-timeout-s",
               str(a.read_timeout_s), "--max-body-mb", str(a.max_body_mb), "--max-points", str(a.max_points),
               "--log-level", "warning", "--no-access-log"]
        with open(log, "wb") as f:
            proc = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, env=self.env)
        self.server = _Server(proc, self.port, time.perf_counter())
        return self.server

    def wait_ready(self, server: _Server) -> float:
        """Seconds from the server's start to ready."""
        client = self.client(retries=0)
        end = time.monotonic() + self.args.startup_timeout
        while time.monotonic() < end:
            if server.proc.poll() is not None:
                raise RuntimeError(f"the server exited with status {server.proc.returncode}: "
                                   f"{self.logs[-1].read_text()[-2000:]}")
            try:
                if client.health().get("ready"):
                    return time.perf_counter() - server.started
            except ServiceError:
                pass
            time.sleep(0.05)
        raise RuntimeError(f"the server was not ready within {self.args.startup_timeout:g} s")

    def stop(self) -> None:
        if self.server is not None and self.server.proc.poll() is None:
            self.server.proc.send_signal(signal.SIGTERM)
            try:
                self.server.proc.wait(60)
            except subprocess.TimeoutExpired:
                self.server.proc.kill()
                self.server.proc.wait()

    def client(self, retries: int = 3, token: str | None = _TOKEN, **kwargs: Any) -> GraspClient:
        assert self.server is not None
        return GraspClient(self.server.url, token=token, retries=retries, **kwargs)

    def metric(self, name: str, **labels: str) -> float:
        """A sample of the server's ``/metrics`` (0 when absent)."""
        _, body = self.client().request("GET", "/metrics")
        want = ",".join(f'{k}="{v}"' for k, v in sorted(labels.items()))
        for line in body.decode().splitlines():
            m = re.match(r"^([a-zA-Z_:][\w:]*)(\{[^}]*\})? (\S+)$", line)
            if m and m.group(1) == name:
                got = ",".join(sorted((m.group(2) or "{}")[1:-1].split(","))) if m.group(2) else ""
                if got == want:
                    return float(m.group(3))
        return 0.0

    # -- raw HTTP for the faults

    def raw(self, head: bytes, parts: list[bytes] | None = None, pause_s: float = 0.0, read: bool = True,
            half_close: bool = False) -> tuple[int | None, str]:
        """A hand-written request: ``(status, body)``, ``(None, reason)`` when no answer came."""
        data = b""
        try:
            with socket.create_connection(("127.0.0.1", self.port), timeout=30) as s:
                try:
                    s.sendall(head)
                    for part in parts or []:
                        if pause_s:
                            time.sleep(pause_s)
                        s.sendall(part)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the server answered (and closed) before the body was complete: read its answer
                if half_close:
                    s.shutdown(socket.SHUT_WR)
                if not read:
                    return None, "closed by the client"
                while True:
                    chunk = s.recv(65536)
                    if not chunk:
                        break
                    data += chunk
                    headers, sep, rest = data.partition(b"\r\n\r\n")
                    m = re.search(rb"content-length: *(\d+)", headers, re.I)
                    if sep and m and len(rest) >= int(m.group(1)):
                        data = headers + sep + rest[: int(m.group(1))]  # this answer only
                        break
        except OSError as exc:
            if not data:
                return None, f"{type(exc).__name__}"
        if not data:
            return None, "no answer"
        return int(data.split(b" ", 2)[1]), data.partition(b"\r\n\r\n")[2].decode("utf-8", "replace")


def _head(path: str, length: int | None, content_type: str = "application/x-npz", token: str | None = _TOKEN,
          extra: str = "") -> bytes:
    lines = [f"POST {path} HTTP/1.1", "Host: 127.0.0.1", f"Content-Type: {content_type}"]
    if length is not None:
        lines.append(f"Content-Length: {length}")
    if token is not None:
        lines.append(f"Authorization: Bearer {token}")
    if extra:
        lines.append(extra)
    return ("\r\n".join(lines) + "\r\n\r\n").encode()


def _npz(**arrays: Any) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _png(arr: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG")
    return buf.getvalue()


def _multipart(parts: list[tuple[str, bytes]], boundary: str = "bench") -> bytes:
    out = b""
    for name, data in parts:
        head = f'--{boundary}\r\nContent-Disposition: form-data; name="{name}"\r\n\r\n'
        out += head.encode() + data + b"\r\n"
    return out + f"--{boundary}--\r\n".encode()


def _identical(plan: RemotePlan, ref: Any) -> bool:
    return (len(plan) == len(ref) and np.array_equal(plan.poses, ref.poses)
            and np.array_equal(plan.final_scores, ref.final_scores)
            and np.array_equal(plan.openings, ref.openings))


# ------------------------------------------------------------------------------------------- phases


def _load(b: _Bench, cloud: np.ndarray, ref: Any) -> list[dict[str, Any]]:
    return [_load_level(b, int(c), cloud, ref) for c in b.args.concurrency.split(",") if c.strip()]


def _load_level(b: _Bench, clients: int, cloud: np.ndarray, ref: Any) -> dict[str, Any]:
    """``--requests`` plans shared by ``clients`` concurrent clients (closed loop)."""
    n = b.args.requests
    shares = [n // clients + (1 if i < n % clients else 0) for i in range(clients)]
    records: list[tuple[str, float, bool]] = []
    lock = threading.Lock()
    busy_before = b.metric("pcfgrasp_rejections_total", reason="busy")
    counts: list[dict[str, int]] = []

    def worker(k: int) -> None:
        c = b.client(retries=b.args.retries, max_wait_s=1.0)
        counts.append(c.counts)
        for _ in range(k):
            t0 = time.perf_counter()
            try:
                plan = c.plan_points(cloud)
                rec = ("ok", time.perf_counter() - t0, _identical(plan, ref))
            except BusyError:
                rec = ("refused", time.perf_counter() - t0, False)
            except ServiceError:
                rec = ("error", time.perf_counter() - t0, False)
            except Exception:  # a lost request: no answer and no clear refusal
                rec = ("lost", time.perf_counter() - t0, False)
            with lock:
                records.append(rec)

    t0 = time.perf_counter()
    threads = [threading.Thread(target=worker, args=(k,)) for k in shares]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    ok = [r for r in records if r[0] == "ok"]
    lat = [r[1] * 1e3 for r in ok]
    lost = sum(r[0] == "lost" for r in records)
    return {
        "clients": clients, "requests": n, "ok": len(ok), "refused": sum(r[0] == "refused" for r in records),
        "errors": sum(r[0] == "error" for r in records), "lost": lost, "answered": len(records) - lost,
        "busy_503": int(b.metric("pcfgrasp_rejections_total", reason="busy") - busy_before),
        "retries": sum(c["retries"] for c in counts),
        "throughput": len(ok) / wall, "p50_ms": _percentile(lat, 50), "p99_ms": _percentile(lat, 99),
        "identical": sum(r[2] for r in ok),
    }


def _fault_cases(b: _Bench, cloud: np.ndarray,
                 depth_view: Any) -> list[tuple[str, tuple[int, ...], Callable[[], Any]]]:
    """``(name, expected statuses, fn() -> (status, body))``; ``()`` expects no answer (the client left)."""
    depth, K, mask = depth_view
    good = _npz(points=cloud)
    pts = "/v1/plan/points"
    nan = cloud.copy()
    nan[0, 0] = np.nan
    inf_K = K.copy()
    inf_K[0, 2] = np.inf
    nan_T = np.eye(4)
    nan_T[1, 3] = np.nan
    limit = int(b.args.max_body_mb * 2**20)
    obj = io.BytesIO()
    with zipfile.ZipFile(obj, "w") as z:
        arr = io.BytesIO()
        np.save(arr, np.array([{"x": 1}], dtype=object), allow_pickle=True)
        z.writestr("points.npy", arr.getvalue())
    bomb = io.BytesIO()
    zeros = np.zeros((int(b.args.max_body_mb * 2**20), 3), np.float32)  # 12x the body limit once inflated
    np.savez_compressed(bomb, points=zeros)
    depth_mm = np.round(np.nan_to_num(depth) * 1000).astype(np.uint16)
    png = _png(depth_mm)
    k_json = json.dumps(K.tolist()).encode()

    def post(body: bytes, path: str = pts, ctype: str = "application/x-npz", token: str | None = _TOKEN,
             query: str = "") -> Callable[[], tuple[int | None, str]]:
        return lambda: b.raw(_head(path + query, len(body), ctype, token) + body)

    def chunked() -> tuple[int | None, str]:
        piece = b"\0" * 65536
        chunk = f"{len(piece):x}\r\n".encode() + piece + b"\r\n"
        return b.raw(_head(pts, None, extra="Transfer-Encoding: chunked"),
                     [chunk] * (limit // len(piece) + 4) + [b"0\r\n\r\n"])

    def slow(total_s: float) -> Callable[[], tuple[int | None, str]]:
        pieces = 20
        size = -(-len(good) // pieces)
        parts = [good[i:i + size] for i in range(0, len(good), size)]
        return lambda: b.raw(_head(pts, len(good)), parts, pause_s=total_s / len(parts))

    many = np.random.default_rng(1).normal([0, 0, 0.8], 0.03, (b.args.max_points + 50_000, 3))
    large = many[: min(150_000, b.args.max_points)].astype(np.float32)
    return [
        ("missing token", (401,), post(good, token=None)),
        ("wrong token", (401,), post(good, token="not-the-token")),
        ("malformed NPZ", (400,), post(b"PK\x03\x04 this is no zip archive" * 8)),
        ("truncated NPZ (complete request)", (400,), post(good[: len(good) // 2])),
        ("NPZ with a pickled object array", (400,), post(obj.getvalue())),
        (f"zip bomb ({len(bomb.getvalue()) // 1000} kB, {zeros.nbytes // 10**6} MB inflated)", (413,),
         post(bomb.getvalue())),
        ("malformed JSON", (400,), post(b'{"points": [[0.1, 0.2, 0.8]', ctype="application/json")),
        ("JSON NaN literal", (400,), post(b'{"points": [[0.1, NaN, 0.8]]}', ctype="application/json")),
        ("malformed PNG (multipart)", (400,),
         post(_multipart([("depth", png[:300]), ("K", k_json)]), "/v1/plan", _MULTIPART)),
        ("NaN in points", (400,), post(_npz(points=nan))),
        ("inf in K", (400,), post(_npz(depth=depth, K=inf_K, mask=mask), "/v1/plan")),
        ("NaN in T_robot_camera", (400,), post(_npz(points=cloud, T_robot_camera=nan_T))),
        ("points of shape (N, 2)", (400,), post(_npz(points=cloud[:, :2]))),
        ("mask of another shape", (400,), post(_npz(depth=depth, K=K, mask=mask[:, :200]), "/v1/plan")),
        ("integer depth without depth_scale", (400,), post(_npz(depth=depth_mm, K=K, mask=mask), "/v1/plan")),
        (f"huge point count ({len(many)} > --max-points)", (413,),
         post(_npz(points=many.astype(np.float32)))),
        (f"large cloud within the limits ({len(large)} points)", (200,), post(_npz(points=large))),
        ("unknown option", (400,), post(good, query="?max_grasps=many")),
        ("unsupported Content-Type", (415,), post(good, ctype="text/plain")),
        ("oversized body (Content-Length)", (413,),
         lambda: b.raw(_head(pts, 100 * 2**20))),
        ("oversized body (chunked, no Content-Length)", (413,), chunked),
        ("truncated body, connection kept open", (408,), lambda: b.raw(_head(pts, len(good)), [good[:1000]])),
        ("body longer than Content-Length", (400,), lambda: b.raw(_head(pts, len(good) // 2) + good)),
        ("slow client within the read limit", (200,), slow(0.4 * b.args.read_timeout_s)),
        ("slow client beyond the read limit", (408,), slow(1.5 * b.args.read_timeout_s)),
        ("disconnect mid-upload", (), lambda: b.raw(_head(pts, len(good)), [good[:2000]], read=False)),
        ("disconnect mid-plan", (), lambda: b.raw(_head(pts, len(good)) + good, read=False)),
        ("half-closed mid-upload", (), lambda: b.raw(_head(pts, len(good)), [good[:2000]], half_close=True)),
        ("valid depth request (multipart PNG + JSON)", (200,),
         post(_multipart([("depth", png), ("mask", _png(mask.astype(np.uint8) * 255)), ("K", k_json),
                          ("depth_scale", b"0.001")]), "/v1/plan", _MULTIPART)),
    ]


def _faults(b: _Bench, cloud: np.ndarray, depth_view: Any) -> list[dict[str, Any]]:
    rows = []
    valid = b.client(retries=5)
    for name, expected, fn in _fault_cases(b, cloud, depth_view):
        status, body = fn()
        one_line, error = False, body if status is None else ""
        if status is not None:
            text = body.strip()
            try:
                doc = json.loads(text)
                one_line = "\n" not in text and ("error" in doc or status == 200)
                error = doc.get("error", f"{len(doc.get('grasps', []))} grasps")
            except ValueError:
                error = text[:60]
        try:
            valid.plan_points(cloud)
            next_ok = True
        except ServiceError as exc:
            next_ok, error = False, f"{error} / next: {exc}"
        rows.append({"case": name, "status": status, "expected": "/".join(map(str, expected)) or "none",
                     "as_expected": (status in expected) if expected else status is None,
                     "one_line": one_line if status is not None else None, "error": str(error)[:90],
                     "next_ok": next_ok})
    return rows


def _soak(b: _Bench, cloud: np.ndarray, ref: Any) -> dict[str, Any]:
    n = b.args.soak
    warm = max(1, min(b.args.warmup, n // 10))
    c = b.client(retries=5)
    pid = b.server.proc.pid  # type: ignore[union-attr]
    lat: list[float] = []
    failures = identical = 0
    rss_warm = rss_max = None
    t0 = time.perf_counter()
    for i in range(n):
        t = time.perf_counter()
        try:
            plan = c.plan_points(cloud)
            identical += _identical(plan, ref)
            lat.append((time.perf_counter() - t) * 1e3)
        except ServiceError:
            failures += 1
        if i + 1 == warm:
            rss_warm = _rss_kib(pid)
        if i + 1 >= warm and (i % 50 == 0 or i + 1 == n):
            rss = _rss_kib(pid)
            if rss is not None:
                rss_max = rss if rss_max is None else max(rss_max, rss)
    wall = time.perf_counter() - t0
    rss_end = _rss_kib(pid)
    growth = None if not rss_warm or rss_end is None else 100.0 * (rss_end - rss_warm) / rss_warm
    return {"requests": n, "warmup": warm, "ok": len(lat), "failures": failures, "identical": identical,
            "throughput": len(lat) / wall, "p50_ms": _percentile(lat, 50), "p99_ms": _percentile(lat, 99),
            "rss_warm_mib": None if rss_warm is None else rss_warm / 1024,
            "rss_end_mib": None if rss_end is None else rss_end / 1024,
            "rss_max_mib": None if rss_max is None else rss_max / 1024, "rss_growth_pct": growth}


def _restart(b: _Bench, cloud: np.ndarray) -> dict[str, Any]:
    stop = threading.Event()
    successes: list[float] = []
    failures: list[str] = []
    client = b.client(retries=1000, backoff_s=0.05, max_wait_s=0.25)

    def keep_planning() -> None:
        while not stop.is_set():
            try:
                client.plan_points(cloud)
                successes.append(time.perf_counter())
            except ServiceError as exc:
                failures.append(str(exc))

    thread = threading.Thread(target=keep_planning)
    thread.start()
    end = time.monotonic() + 120
    while len(successes) < 5 and time.monotonic() < end:
        time.sleep(0.02)
    old = b.server
    assert old is not None
    t_kill = time.perf_counter()
    old.proc.kill()
    old.proc.wait()
    new = b.start()
    ready_s = b.wait_ready(new)
    n_before = sum(t < t_kill for t in successes)
    while sum(t > t_kill for t in successes) < 5 and time.monotonic() < end + 120:
        time.sleep(0.02)
    stop.set()
    thread.join(120)
    after = [t for t in successes if t > t_kill]
    return {"killed_status": old.proc.returncode, "ready_s": ready_s,
            "downtime_s": (after[0] - t_kill) if after else None, "plans_before": n_before,
            "plans_after": len(after), "client_failures": len(failures),
            "refused_retried": client.counts["connection_errors"] + client.counts["busy"],
            "failure_examples": failures[:3]}


def _shutdown(b: _Bench, cloud: np.ndarray) -> dict[str, Any]:
    outcomes: dict[str, int] = {"ok": 0, "refused_503": 0, "refused_connection": 0, "lost": 0}
    lost: list[str] = []
    lock = threading.Lock()
    go = threading.Event()
    done = [0]

    def worker() -> None:
        c = b.client(retries=0, timeout=120)
        while True:
            try:
                c.plan_points(cloud)
                key = "ok"
                with lock:
                    done[0] += 1
            except BusyError:
                key = "refused_503"
            except UnavailableError as exc:
                key = "refused_connection" if "ConnectionRefusedError" in str(exc) else "lost"
                if key == "lost":
                    lost.append(str(exc))
            except ServiceError as exc:
                key = "lost"
                lost.append(str(exc))
            with lock:
                outcomes[key] += 1
            if key == "refused_connection" or (go.is_set() and key != "ok"):
                return

    threads = [threading.Thread(target=worker) for _ in range(4)]
    for t in threads:
        t.start()
    end = time.monotonic() + 120
    while done[0] < 8 and time.monotonic() < end:
        time.sleep(0.02)
    server = b.server
    assert server is not None
    t0 = time.perf_counter()
    go.set()
    server.proc.send_signal(signal.SIGTERM)
    status = server.proc.wait(120)
    stop_s = time.perf_counter() - t0
    for t in threads:
        t.join(120)
    return {**outcomes, "exit_status": status, "stop_s": stop_s, "lost_examples": lost[:3]}


# ------------------------------------------------------------------------------------------- the run


def _inputs(args: argparse.Namespace) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray], Any]:
    """The object cloud, one depth view (depth m, K, mask) and the in-process planner's plan of the cloud."""
    from pcfgrasp.inference.config import PlannerConfig
    from pcfgrasp.inference.demo import demo_scene
    from pcfgrasp.inference.planner import GraspPlanner, load_planner

    obs = demo_scene("mug", seed=0).observation
    pts = obs.object_points((0.2, 1.8))
    rng = np.random.default_rng(0)
    cloud = pts[rng.choice(len(pts), min(args.points, len(pts)), replace=False)].astype(np.float32)
    config = PlannerConfig(max_grasps=args.max_grasps, threads=args.threads)
    if args.random:
        planner = GraspPlanner.random_init("compact", "pcf", seed=0, config=config)
    else:
        planner = load_planner(args.weights, None, True, config)
    return cloud, (obs.depth, obs.K, obs.mask), planner.plan(cloud)


_LOAD_COLUMNS = [Column("clients", 7, ">"), Column("requests", 8, ">"), Column("ok", 4, ">"),
                 Column("answered", 8, ">"), Column("lost", 4, ">"), Column("busy_503", 8, ">", title="503s"),
                 Column("throughput", 10, ">", ".2f", title="plans/s"), Column("p50_ms", 7, ">", ".0f"),
                 Column("p99_ms", 7, ">", ".0f"), Column("identical", 9, ">")]
_FAULT_COLUMNS = [Column("case", 44), Column("status", 6, ">"), Column("expected", 8, ">"),
                  Column("one_line", 8, ">"), Column("next_ok", 7, ">"), Column("error", 0)]


def run(args: argparse.Namespace) -> int:
    """Run the phases of ``--phases`` and print their tables (module docstring)."""
    phases = [p.strip() for p in args.phases.split(",") if p.strip()]
    unknown = sorted(set(phases) - set(PHASES))
    if unknown:
        raise ValueError(f"--phases: unknown {unknown} (expected some of {', '.join(PHASES)})")
    for name in ("requests", "soak", "points", "max_grasps"):
        if getattr(args, name) < 1:
            value = getattr(args, name)
            raise ValueError(f"--{name.replace('_', '-')}: expected a positive number, got {value}")
    cloud, depth_view, ref = _inputs(args)
    out: dict[str, Any] = {"settings": {k: v for k, v in vars(args).items() if k != "func"},
                           "reference": {"grasps": len(ref), "weights": ref.info.get("weights"),
                                         "plan_ms": ref.timings.get("total")}}
    with tempfile.TemporaryDirectory(prefix="pcfgrasp-bench-serve-") as tmp:
        b = _Bench(args, Path(tmp))
        try:
            server = b.start()
            out["startup_ready_s"] = b.wait_ready(server)
            health = b.client().health()
            print(f"server: {health['planner']} on {server.url}, ready after {out['startup_ready_s']:.1f} s; "
                  f"{len(cloud)} object points, max {args.max_grasps} grasps, queue {args.queue}; "
                  f"in-process reference: {len(ref)} grasps")
            if "load" in phases:
                out["load"] = _load(b, cloud, ref)
                print("\nload (clients retry 503 busy answers; latency at the client, retries included)")
                print(format_table(_LOAD_COLUMNS, out["load"]))
            if "faults" in phases:
                out["faults"] = _faults(b, cloud, depth_view)
                print("\nfaults (each followed by a valid request)")
                print(format_table(_FAULT_COLUMNS, out["faults"]))
            if "soak" in phases:
                s = out["soak"] = _soak(b, cloud, ref)
                print(f"\nsoak: {s['requests']} sequential plans, {s['ok']} ok, {s['failures']} failed, "
                      f"{s['identical']} identical to in-process; {s['throughput']:.2f} plans/s, p50 "
                      f"{s['p50_ms']:.0f} ms, p99 {s['p99_ms']:.0f} ms; RSS after {s['warmup']} plans "
                      f"{_mib(s['rss_warm_mib'])}, at the end {_mib(s['rss_end_mib'])} (max "
                      f"{_mib(s['rss_max_mib'])}): growth {_pct(s['rss_growth_pct'])}")
            if "restart" in phases:
                r = out["restart"] = _restart(b, cloud)
                print(f"\nrestart: SIGKILL (status {r['killed_status']}), new server ready after "
                      f"{r['ready_s']:.1f} s; the client's downtime {r['downtime_s']:.1f} s, "
                      f"{r['client_failures']} failed requests, {r['refused_retried']} refusals retried; "
                      f"{r['plans_before']} plans before, {r['plans_after']} after")
            if "shutdown" in phases:
                d = out["shutdown"] = _shutdown(b, cloud)
                print(f"\nshutdown: SIGTERM with 4 clients planning: {d['ok']} ok, {d['refused_503']} "
                      f"refused (503), {d['refused_connection']} refused connections, {d['lost']} lost; "
                      f"exit status {d['exit_status']} after {d['stop_s']:.1f} s")
        finally:
            b.stop()
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2, default=str) + "\n")
    return 0


def _mib(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.0f} MiB"


def _pct(v: float | None) -> str:
    return "n/a" if v is None else f"{v:+.1f} %"

