"""The grasp service (``pcfgrasp serve``) and its client: every endpoint, the token, the limits, the queue's
refusal, bad input, graceful shutdown and the page in a real headless browser.

Most tests talk to the application through FastAPI's TestClient; the ones that need real sockets (partial
bodies, disconnects, the client's retries, shutdown, the browser) run uvicorn on a free loopback port in a
thread of this process. The planner is a tiny random network (128 points): the tests check the wiring and
that the service answers exactly what the in-process planner returns, not grasp quality. Nothing here
asserts a duration: waits poll a condition with a generous limit.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import warnings
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

pytest.importorskip("fastapi", reason="the serve extra is not installed (pip install -e '.[serve]')")
pytest.importorskip("uvicorn", reason="the serve extra is not installed (pip install -e '.[serve]')")

with warnings.catch_warnings():  # newer Starlette versions prefer httpx2 for the TestClient
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from _helpers import tiny_grasp
from pcfgrasp.client import AuthError, BusyError, GraspClient, RejectedError, RemotePlan, UnavailableError
from pcfgrasp.inference.config import PlannerConfig
from pcfgrasp.inference.demo import demo_scene
from pcfgrasp.inference.planner import GraspPlanner
from pcfgrasp.inference.preprocess import PreprocessConfig
from pcfgrasp.models import build_model
from pcfgrasp.models.pretrained import WeightsNotFoundError
from pcfgrasp.observation import Observation
from pcfgrasp.service.app import create_app
from pcfgrasp.service.server import run_server
from pcfgrasp.service.settings import ServiceSettings

REPO = Path(__file__).resolve().parents[1]
NPZ = {"content-type": "application/x-npz"}


# ------------------------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def planner() -> GraspPlanner:
    """A tiny random planner: 128 points, one torch thread (deterministic), at most 5 grasps."""
    torch.manual_seed(0)
    cfg = PlannerConfig(preprocess=PreprocessConfig(n_points=128), threads=1, max_grasps=5)
    return GraspPlanner(build_model(tiny_grasp()), cfg, "cpu", trained=False, source="random:tiny")


@pytest.fixture(scope="module")
def view():
    """One rendered box view: depth (metres), K, mask, and the camera pose in a robot frame."""
    obs = demo_scene("box", seed=1).observation
    T = np.eye(4)
    T[:3, 3] = (0.5, 0.1, 0.6)
    T[:3, :3] = [[0, -1, 0], [-1, 0, 0], [0, 0, -1]]  # camera looking down at the table
    return obs, T


@pytest.fixture(scope="module")
def cloud(view) -> np.ndarray:
    """600 of the box's points (camera frame, metres)."""
    obs, _ = view
    pts = obs.object_points((0.2, 1.8))
    return pts[np.random.default_rng(0).choice(len(pts), 600, replace=False)]


def _npz(**arrays: Any) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _png(arr: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG")
    return buf.getvalue()


def _wait_until(condition: Callable[[], Any], what: str, limit_s: float = 30.0) -> Any:
    """Poll ``condition`` until it is truthy (a wait, not a timed assertion: the limit only ends a hang)."""
    end = time.monotonic() + limit_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"gave up waiting for {what}")
        time.sleep(0.01)


@contextlib.contextmanager
def _test_client(settings: ServiceSettings, loader: Callable[[], Any],
                 ready: bool = True) -> Iterator[TestClient]:
    app = create_app(settings, loader)
    with TestClient(app) as client:
        if ready:
            _wait_until(lambda: client.get("/health/ready").status_code == 200, "the planner to load")
        yield client


@pytest.fixture(scope="module")
def client(planner) -> Iterator[TestClient]:
    with _test_client(ServiceSettings(), lambda: planner) as c:
        yield c


def _one_line_error(response: Any) -> str:
    """The one-line ``error`` of a refusal (and a check that it is one line of JSON)."""
    text = response.text
    assert "\n" not in text.strip(), text
    doc = json.loads(text)
    assert set(doc) <= {"error", "retry_after_s", "ready"}, doc
    assert isinstance(doc["error"], str) and doc["error"] and "\n" not in doc["error"]
    return doc["error"]


class GatedPlanner:
    """A planner stub whose ``plan`` blocks until ``release`` is set (the queue and shutdown tests); the
    grasps come from a real planner."""

    def __init__(self, inner: GraspPlanner) -> None:
        self.inner = inner
        self.config = inner.config
        self.trained = False
        self.source = "gated"
        self.started = threading.Event()
        self.release = threading.Event()
        self.calls = 0

    def plan(self, observation: Any, **kwargs: Any) -> Any:
        self.calls += 1
        self.started.set()
        if not self.release.wait(60):
            raise RuntimeError("the test never opened the gate")
        return self.inner.plan(observation, **kwargs)

    def plan_scene(self, observation: Any, object_ids: Any = None) -> Any:
        return self.inner.plan_scene(observation, object_ids)


@contextlib.contextmanager
def _serving(settings: ServiceSettings, loader: Callable[[], Any]) -> Iterator[tuple[str, Any]]:
    """A real uvicorn server on a free loopback port, in a thread: ``(url, server)``."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    servers: list[Any] = []
    codes: list[int] = []
    thread = threading.Thread(
        target=lambda: codes.append(run_server(settings, loader, log_level="warning", access_log=False,
                                               sockets=[sock], on_server=servers.append)),
        daemon=True,
    )
    thread.start()
    url = f"http://127.0.0.1:{port}"
    try:
        _wait_until(lambda: servers and servers[0].started, "uvicorn to start")
        GraspClient(url, token=settings.token).wait_ready(30)
        yield url, servers[0]
    finally:
        if servers:
            servers[0].should_exit = True
        thread.join(60)
        sock.close()
    assert codes == [0], codes


def _raw(port: int, head: bytes, parts: list[bytes] = (), pause_s: float = 0.0, read: bool = True,
         timeout_s: float = 30.0) -> tuple[int, bytes] | None:
    """Send a hand-written HTTP request (headers, then body parts with pauses); ``(status, body)``."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as s:
        s.sendall(head)
        for part in parts:
            if pause_s:
                time.sleep(pause_s)
            s.sendall(part)
        if not read:
            return None
        data = b""
        while True:
            try:
                chunk = s.recv(65536)
            except ConnectionResetError:
                break
            if not chunk:
                break
            data += chunk
            if b"\r\n\r\n" in data:
                head_part, _, rest = data.partition(b"\r\n\r\n")
                m = re.search(rb"content-length: *(\d+)", head_part, re.I)
                if m and len(rest) >= int(m.group(1)):
                    break
    status = int(data.split(b" ", 2)[1])
    return status, data.partition(b"\r\n\r\n")[2]


def _port(url: str) -> int:
    return int(url.rsplit(":", 1)[1])


# ------------------------------------------------------------------------------------------- endpoints


def test_health_metrics_and_empty_page(client) -> None:
    r = client.get("/health/live")
    assert r.status_code == 200 and r.json() == {"live": True}
    doc = client.get("/health/ready").json()
    assert doc["ready"] is True and doc["trained"] is False and doc["weights"] == "random:tiny"
    assert doc["queue"]["capacity"] == 9 and doc["limits"]["max_body_bytes"] == 64 * 2**20
    r = client.get("/metrics")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    for name in ("pcfgrasp_ready 1.0", "pcfgrasp_queue_capacity 9.0", "pcfgrasp_queue_length 0.0",
                 'pcfgrasp_requests_total{endpoint="/health/ready",status="200"}', "process_resident_memory"):
        assert name in r.text, name
    r = client.get("/nowhere")
    assert r.status_code == 404 and _one_line_error(r) == "Not Found: GET /nowhere"
    r = client.get("/v1/plan")
    assert r.status_code == 405 and "GET /v1/plan" in _one_line_error(r)


def test_empty_page_before_any_plan(planner) -> None:
    with _test_client(ServiceSettings(), lambda: planner) as c:
        r = c.get("/")
        assert r.status_code == 200 and 'id="empty"' in r.text and "no plan yet" in r.text


def test_ready_only_once_loaded_and_load_errors(planner) -> None:
    gate = threading.Event()

    def slow_loader() -> GraspPlanner:
        gate.wait(30)
        return planner

    with _test_client(ServiceSettings(), slow_loader, ready=False) as c:
        assert c.get("/health/live").status_code == 200
        r = c.get("/health/ready")
        assert r.status_code == 503 and _one_line_error(r) == "not ready: loading the planner"
        assert r.json()["ready"] is False
        r = c.post("/v1/plan/points", content=_npz(points=np.zeros((100, 3))), headers=NPZ)
        assert r.status_code == 503 and r.headers["retry-after"] == "1"
        gate.set()
        _wait_until(lambda: c.get("/health/ready").status_code == 200, "the planner to load")

    def failing_loader() -> GraspPlanner:
        raise WeightsNotFoundError("weights: no 'nope' weights in /nowhere")

    errors: list[BaseException] = []
    app = create_app(ServiceSettings(), failing_loader, on_load_error=errors.append)
    with TestClient(app) as c:
        _wait_until(lambda: errors, "the load error")
        r = c.get("/health/ready")
        assert r.status_code == 503
        assert _one_line_error(r) == ("not ready: the planner failed to load: weights: no 'nope' weights in "
                                      "/nowhere")


def test_plan_points_is_the_in_process_plan(client, planner, cloud, tmp_path) -> None:
    r = client.post("/v1/plan/points?collision=false", content=_npz(points=cloud), headers=NPZ)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "application/json" and "plan;dur=" in r.headers["server-timing"]
    doc = r.json()
    local = planner.with_config(collision=False)
    ref = local.plan(cloud)
    assert len(ref) == 5
    # exactly what `pcfgrasp predict` writes to grasps.json: the same writer, the same layout
    written = json.loads(Path(ref.save(tmp_path, formats=("json",))["json"]).read_text())
    assert set(doc) == set(written) and doc["grasps"] == written["grasps"]
    assert doc["metadata"]["config"] == json.loads(json.dumps(dataclasses.asdict(local.config)))
    assert doc["metadata"]["kind"] == "points" and doc["metadata"]["untrained"] is True
    assert doc["metadata"]["input"] == "POST /v1/plan/points"
    plan = RemotePlan.from_document(doc)
    np.testing.assert_array_equal(plan.poses, ref.poses)
    for name in ("widths", "openings", "scores", "final_scores", "contacts"):
        np.testing.assert_array_equal(getattr(plan, name), getattr(ref, name), err_msg=name)
    assert plan.poses_robot is None and plan.object_ids is None and plan.info["n_candidates"] == 128
    # the document method is the writer's own document
    assert ref.document()["grasps"] == written["grasps"]


def test_plan_depth_npz_json_and_multipart_agree(client, planner, view) -> None:
    obs, T = view
    depth_mm = np.round(np.nan_to_num(obs.depth) * 1000).astype(np.uint16)
    r_npz = client.post("/v1/plan", headers=NPZ, content=_npz(depth=depth_mm, K=obs.K, mask=obs.mask,
                                                               depth_scale=0.001, T_robot_camera=T))
    assert r_npz.status_code == 200, r_npz.text
    r_multi = client.post(
        "/v1/plan",
        files={"depth": ("depth.png", _png(depth_mm), "image/png"),
               "mask": ("mask.png", _png(obs.mask.astype(np.uint8) * 255), "image/png")},
        data={"K": json.dumps({"fx": obs.K[0, 0], "fy": obs.K[1, 1], "cx": obs.K[0, 2], "cy": obs.K[1, 2]}),
              "depth_scale": "0.001", "T_robot_camera": json.dumps(T.tolist())},
    )
    assert r_multi.status_code == 200, r_multi.text
    assert r_npz.json()["grasps"] == r_multi.json()["grasps"]
    ref = planner.plan(depth=depth_mm, K=obs.K, mask=obs.mask, depth_scale=0.001, T_robot_camera=T)
    plan = RemotePlan.from_document(r_npz.json())
    assert len(plan) == len(ref)
    np.testing.assert_array_equal(plan.poses, ref.poses)
    np.testing.assert_array_equal(plan.final_scores, ref.final_scores)
    np.testing.assert_allclose(plan.poses_robot, T @ plan.poses, atol=1e-12)
    np.testing.assert_array_equal(plan.T_robot_camera, T)
    # the Franka TCP at the grasp and the pre-grasp (the planner's 10 cm), as the planner's own result
    from pcfgrasp.arm import pregrasp_poses
    from pcfgrasp.gripper import tcp_poses

    np.testing.assert_allclose(plan.tcp_robot, tcp_poses(ref.poses_robot), atol=1e-12)
    np.testing.assert_allclose(plan.pregrasp_tcp_robot, tcp_poses(pregrasp_poses(ref.poses_robot, 0.1)),
                               atol=1e-12)
    assert plan.pregrasp_offset == ref.pregrasp_offset == 0.1
    # float metres as JSON (a small crop keeps the body small) plans too
    r_json = client.post("/v1/plan/points", json={"points": obs.object_points((0.2, 1.8))[::4].tolist()},
                         params={"collision": "false", "max_grasps": "2"})
    assert r_json.status_code == 200 and len(r_json.json()["grasps"]) <= 2


def test_scene_mode_groups_grasps_by_object(client, planner, cloud, tmp_path) -> None:
    points = np.concatenate([cloud, cloud + np.array([0.25, 0.0, 0.0])])
    labels = np.repeat([1, 2], len(cloud)).astype(np.int32)
    r = client.post("/v1/plan/points?collision=false", headers=NPZ, content=_npz(points=points,
                                                                               point_labels=labels))
    assert r.status_code == 200, r.text
    doc = r.json()
    assert doc["metadata"]["kind"] == "scene" and set(doc["objects"]) == {"1", "2"}
    ref = planner.with_config(collision=False).plan_scene(Observation(points=points, point_labels=labels))
    assert doc["grasps"] == ref.document()["grasps"]
    written = json.loads(Path(ref.save(tmp_path, formats=("json",))["json"]).read_text())
    assert written["objects"] == doc["objects"] and written["grasps"] == doc["grasps"]
    plan = RemotePlan.from_document(doc)
    assert sorted(set(plan.object_ids.tolist())) == [1, 2]
    assert len(plan.of_object(2)) == doc["objects"]["2"]["count"]
    # one object of the labelled cloud: segment_id picks it (single-object mode)
    r = client.post("/v1/plan/points?collision=false", headers=NPZ,
                    content=_npz(points=points, point_labels=labels, segment_id=2))
    assert r.status_code == 200 and "objects" not in r.json()
    r = client.post("/v1/plan/points", headers=NPZ, content=_npz(points=points, point_labels=labels,
                                                                   object_ids=np.array([3])))
    assert r.status_code == 400 and _one_line_error(r).startswith("object_ids: [3] not among")


def test_options_are_checked(client, cloud) -> None:
    body = _npz(points=cloud)
    r = client.post("/v1/plan/points?collision=false&max_grasps=2", content=body, headers=NPZ)
    assert r.status_code == 200 and len(r.json()["grasps"]) == 2
    assert r.json()["metadata"]["config"]["max_grasps"] == 2
    r = client.post("/v1/plan/points?opening_fit_check=false", content=body, headers=NPZ)
    assert r.status_code == 200 and r.json()["metadata"]["config"]["opening_fit_check"] is False
    r = client.post("/v1/plan/points?completion_collision_min_points=3", content=body, headers=NPZ)
    assert r.status_code == 200 and r.json()["metadata"]["config"]["completion_collision_min_points"] == 3
    r = client.post("/v1/plan/points?support_plane=false", content=body, headers=NPZ)
    assert r.status_code == 200 and r.json()["metadata"]["config"]["support_plane"] is False
    # a pre-grasp farther than the checked approach path is refused; with a robot frame the TCP of a
    # shorter one lies that far back along the approach
    r = client.post("/v1/plan/points?collision=false&pregrasp_offset=0.3", content=body, headers=NPZ)
    assert r.status_code == 200 and r.json()["pregrasp_offset"] == 0.3
    r = client.post("/v1/plan/points?pregrasp_offset=0.3", content=body, headers=NPZ)
    assert r.status_code == 400 and _one_line_error(r).startswith("pregrasp_offset")
    T = np.eye(4)
    T[:3, 3] = (0.5, 0.0, 0.6)
    r = client.post("/v1/plan/points?collision=false&pregrasp_offset=0.05&max_grasps=3", headers=NPZ,
                    content=_npz(points=cloud, T_robot_camera=T))
    assert r.status_code == 200, r.text
    plan = RemotePlan.from_document(r.json())
    step = plan.tcp_robot[:, :3, 3] - plan.pregrasp_tcp_robot[:, :3, 3]
    np.testing.assert_allclose(step, 0.05 * plan.poses_robot[:, :3, 2], atol=1e-12)
    assert plan.pregrasp_offset == 0.05
    for query, message in (
        ("completion_collision_min_points=-1", "completion_collision_min_points: expected"),
        ("opening=half", "opening: expected one of"),
        ("opening=auto&opening_fit_check=false", "opening_fit_check: False is only possible"),
        ("threads=4", "threads: unknown option"),
        ("collision=maybe", "collision: expected true or false, got 'maybe'"),
        ("max_grasps=1&max_grasps=2", "max_grasps: given more than once"),
        ("score_threshold=nan", "score_threshold: expected a finite number"),
        ("robot_base_xy=1", "robot_base_xy: expected 'x,y' in metres"),
    ):
        r = client.post(f"/v1/plan/points?{query}", content=body, headers=NPZ)
        assert r.status_code == 400, (query, r.text)
        assert _one_line_error(r).startswith(message), (query, r.text)


# ------------------------------------------------------------------------------------------- bad input


def _object_npz() -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        arr = io.BytesIO()
        np.save(arr, np.array([{"a": 1}], dtype=object), allow_pickle=True)
        z.writestr("points.npy", arr.getvalue())
    return buf.getvalue()


def _zip_bomb() -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, points=np.zeros((2_000_000, 3), np.float32))  # 24 MB inflated, ~23 kB sent
    return buf.getvalue()


def _multipart(parts: list[tuple[str, bytes]], boundary: str = "b0undary", close: bool = True) -> bytes:
    out = b""
    for name, data in parts:
        head = f"--{boundary}\r\nContent-Disposition: form-data; name=\"{name}\"\r\n\r\n"
        out += head.encode() + data + b"\r\n"
    return out + (f"--{boundary}--\r\n".encode() if close else b"")


MULTI = {"content-type": "multipart/form-data; boundary=b0undary"}


def _bad_cases(view, cloud) -> list[tuple[str, str, bytes, dict[str, str], int, str]]:
    obs, T = view
    K, depth, mask = obs.K, obs.depth, obs.mask
    nan_points = cloud.copy()
    nan_points[3, 1] = np.nan
    inf_K = K.copy()
    inf_K[0, 0] = np.inf
    nan_T = T.copy()
    nan_T[0, 3] = np.nan
    good_npz = _npz(points=cloud)
    png = _png(np.round(np.nan_to_num(depth) * 1000).astype(np.uint16))
    return [
        ("garbage npz", "/v1/plan/points", b"\x00not a zip" * 10, NPZ, 400,
         "body: not a readable NPZ archive"),
        ("truncated npz", "/v1/plan/points", good_npz[: len(good_npz) // 2], NPZ, 400,
         "body: not a readable NPZ archive"),
        ("pickled object array", "/v1/plan/points", _object_npz(), NPZ, 400,
         "points: object arrays are refused (they need pickle)"),
        ("zip bomb", "/v1/plan/points", _zip_bomb(), NPZ, 413, "body: the NPZ arrays hold 24000128 bytes"),
        ("empty body", "/v1/plan/points", b"", NPZ, 400, "body: empty"),
        ("text body", "/v1/plan/points", b"1 2 3", {"content-type": "text/plain"}, 415,
         "Content-Type: text/plain is not accepted"),
        ("malformed JSON", "/v1/plan/points", b'{"points": [[1, 2, 3]', {"content-type": "application/json"},
         400, "body: not valid JSON"),
        ("JSON NaN literal", "/v1/plan/points", b'{"points": [[0, 0, NaN]]}',
         {"content-type": "application/json"}, 400, "body: not valid JSON (NaN is not a JSON number)"),
        ("ragged JSON", "/v1/plan/points", b'{"points": [[0, 0, 1], [0, 1]]}',
         {"content-type": "application/json"}, 400, "points: expected a numeric array"),
        ("JSON list body", "/v1/plan/points", b"[1, 2]", {"content-type": "application/json"}, 400,
         "body: expected a JSON object of fields"),
        ("NaN points", "/v1/plan/points", _npz(points=nan_points), NPZ, 400, "points:"),
        ("wrong points shape", "/v1/plan/points", _npz(points=cloud[:, :2]), NPZ, 400,
         "points: expected shape (N, 3), got (600, 2)"),
        ("too few points", "/v1/plan/points", _npz(points=cloud[:10]), NPZ, 400, "points:"),
        ("points in millimetres", "/v1/plan/points", _npz(points=cloud * 1000), NPZ, 400, "millimetres"),
        ("unknown field", "/v1/plan/points", _npz(points=cloud, colour=np.zeros(3)), NPZ, 400,
         "colour: unknown field of POST /v1/plan/points"),
        ("missing points", "/v1/plan/points", _npz(point_labels=np.zeros(3, int)), NPZ, 400,
         "points: missing"),
        ("NaN T_robot_camera", "/v1/plan/points", _npz(points=cloud, T_robot_camera=nan_T), NPZ, 400,
         "T_robot_camera: contains NaN or inf"),
        ("inf in K", "/v1/plan", _npz(depth=depth, K=inf_K, mask=mask), NPZ, 400,
         "K: camera matrix contains NaN or inf"),
        ("transposed K", "/v1/plan", _npz(depth=depth, K=K.T, mask=mask), NPZ, 400, "a transposed K?"),
        ("mask of another shape", "/v1/plan", _npz(depth=depth, K=K, mask=mask[:100]), NPZ, 400,
         "mask: shape (100, 640) differs"),
        ("integer depth without unit", "/v1/plan",
         _npz(depth=(np.nan_to_num(depth) * 1000).astype(np.uint16), K=K, mask=mask), NPZ, 400,
         "depth_scale: integer depth"),
        ("missing K", "/v1/plan", _npz(depth=depth, mask=mask), NPZ, 400, "K: missing"),
        ("empty mask", "/v1/plan", _npz(depth=depth, K=K, mask=np.zeros_like(mask)), NPZ, 400, "mask"),
        ("depth of 3 dims", "/v1/plan", _npz(depth=depth[None], K=K), NPZ, 400, "depth:"),
        ("too many pixels", "/v1/plan", _npz(depth=np.zeros((700, 700), np.float32), K=K), NPZ, 413,
         "depth: 490000 values exceed the limit of 307200 pixels"),
        ("too many points", "/v1/plan/points", _npz(points=np.zeros((20_001, 3), np.float32)), NPZ, 413,
         "points: 20001 points exceed the limit of 20000"),
        ("malformed PNG", "/v1/plan",
         _multipart([("depth", png[:200]), ("K", json.dumps(K.tolist()).encode())]), MULTI, 400,
         "depth: not a readable PNG image"),
        ("multipart without end", "/v1/plan", _multipart([("depth", png)], close=False), MULTI, 400,
         "body: truncated multipart/form-data"),
        ("multipart bad JSON field", "/v1/plan", _multipart([("depth", png), ("K", b"[[1, 2")]), MULTI, 400,
         "K: not valid JSON"),
        ("multipart without boundary", "/v1/plan", b"--x\r\n", {"content-type": "multipart/form-data"}, 400,
         "Content-Type: multipart/form-data without a boundary"),
        ("body over the limit", "/v1/plan/points", b"\0" * (4 * 2**20 + 1), NPZ, 413,
         "body: Content-Length 4194305 exceeds the limit of 4194304 bytes"),
    ]


def test_bad_input_is_a_one_line_4xx_and_the_server_keeps_serving(planner, view, cloud) -> None:
    settings = ServiceSettings(max_body_bytes=4 * 2**20, max_decoded_bytes=16 * 2**20, max_points=20_000,
                               max_pixels=640 * 480)
    with _test_client(settings, lambda: planner) as c:
        for name, path, body, headers, status, message in _bad_cases(view, cloud):
            r = c.post(path, content=body, headers=headers)
            assert r.status_code == status, (name, r.status_code, r.text)
            assert message in _one_line_error(r), (name, r.text)
        # a body without Content-Length (chunked) is counted while it is read
        r = c.post("/v1/plan/points", content=iter([b"\0" * 2_100_000, b"\0" * 2_100_000]), headers=NPZ)
        assert r.status_code == 413 and _one_line_error(r) == "body: more than 4194304 bytes (--max-body-mb)"
        r = c.post("/v1/plan/points?collision=false", content=_npz(points=cloud), headers=NPZ)
        assert r.status_code == 200 and len(r.json()["grasps"]) == 5
        metrics = c.get("/metrics").text
        assert 'pcfgrasp_rejections_total{reason="bad_input"}' in metrics
        assert 'pcfgrasp_rejections_total{reason="too_large"} 5.0' in metrics


def test_bearer_token(planner, cloud, caplog) -> None:
    token = "s3cret-Token_value"
    with caplog.at_level("DEBUG"), _test_client(ServiceSettings(token=token), lambda: planner) as c:
        assert c.get("/health/live").status_code == 200 and c.get("/health/ready").status_code == 200
        for headers, message in (({}, "unauthorized: missing bearer token"),
                                 ({"authorization": "Bearer wrong"}, "unauthorized: wrong bearer token"),
                                 ({"authorization": f"Basic {token}"}, "unauthorized: expected the header"),
                                 ({"authorization": f"Bearer {token}x"}, "unauthorized: wrong bearer token")):
            for method, path in (("POST", "/v1/plan/points"), ("GET", "/metrics"), ("GET", "/")):
                r = c.request(method, path, content=_npz(points=cloud) if method == "POST" else None,
                              headers={**NPZ, **headers})
                assert r.status_code == 401, (path, headers, r.text)
                assert _one_line_error(r).startswith(message) and token not in r.text
                assert r.headers["www-authenticate"].startswith("Bearer")
        r = c.post("/v1/plan/points?collision=false", content=_npz(points=cloud),
                   headers={**NPZ, "authorization": f"Bearer {token}"})
        assert r.status_code == 200
        assert c.get("/metrics", headers={"authorization": f"bearer {token}"}).status_code == 200
    assert token not in caplog.text
    assert "token=" not in repr(ServiceSettings(token=token))


# ------------------------------------------------------------------------------------------- the queue


def test_full_queue_answers_503_with_retry_after(planner, cloud) -> None:
    gate = GatedPlanner(planner)
    with _test_client(ServiceSettings(queue_size=1), lambda: gate) as c:
        service = c.app.state.service
        answers: dict[str, Any] = {}

        def post(key: str) -> None:
            answers[key] = c.post("/v1/plan/points", content=_npz(points=cloud), headers=NPZ)

        first = threading.Thread(target=post, args=("first",))
        first.start()
        assert gate.started.wait(30)
        second = threading.Thread(target=post, args=("second",))
        second.start()
        _wait_until(lambda: service.queue.in_use == 2, "the second request to wait in the queue")
        r = c.post("/v1/plan/points", content=_npz(points=cloud), headers=NPZ)
        assert r.status_code == 503 and int(r.headers["retry-after"]) >= 1
        assert _one_line_error(r).startswith("busy: 2 plan requests are queued or planning (queue size 1")
        assert r.json()["retry_after_s"] > 0
        gate.release.set()
        first.join(60)
        second.join(60)
        assert answers["first"].status_code == 200 and answers["second"].status_code == 200
        assert answers["first"].json()["grasps"] == answers["second"].json()["grasps"]
        assert service.queue.in_use == 0
        assert 'pcfgrasp_rejections_total{reason="busy"} 1.0' in c.get("/metrics").text


def test_time_limit_answers_504_and_skips_the_queued_plan(planner, cloud) -> None:
    gate = GatedPlanner(planner)
    with _test_client(ServiceSettings(timeout_s=0.3, queue_size=2), lambda: gate) as c:
        answers: dict[str, Any] = {}
        threads = [threading.Thread(target=lambda k=k: answers.__setitem__(
            k, c.post("/v1/plan/points", content=_npz(points=cloud), headers=NPZ))) for k in ("a", "b")]
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
        assert answers["a"].status_code == answers["b"].status_code == 504
        assert {_one_line_error(answers[k]).split(";")[1].strip() for k in "ab"} == {
            "planning when it expired", "still queued when it expired"}
        gate.release.set()
        service = c.app.state.service
        _wait_until(lambda: service.queue.in_use == 0, "the running plan to finish")
        assert gate.calls == 1  # the queued plan was skipped
        # the service still plans: with a time limit that a real plan on a busy machine can meet
        service.settings = dataclasses.replace(service.settings, timeout_s=60.0)
        r = c.post("/v1/plan/points", content=_npz(points=cloud), headers=NPZ)
        assert r.status_code == 200


# ------------------------------------------------------------------------------------------- real sockets


def test_slow_truncated_and_abandoned_bodies_on_a_real_server(planner, cloud) -> None:
    # a read time limit that a loaded machine meets for the slow client's two chunks 0.1 s apart
    settings = ServiceSettings(read_timeout_s=2.0, max_body_bytes=2**20)
    body = _npz(points=cloud)
    with _serving(settings, lambda: planner) as (url, server):
        port = _port(url)
        head = (f"POST /v1/plan/points?collision=false HTTP/1.1\r\nHost: x\r\nContent-Type: application/x-npz"
                f"\r\nContent-Length: {len(body)}\r\n\r\n").encode()
        # a slow client within the limit is served
        status, answer = _raw(port, head, [body[:5000], body[5000:]], pause_s=0.1)
        assert status == 200 and len(json.loads(answer)["grasps"]) == 5
        # a body that stops half-way (connection left open) is refused after the read time limit
        status, answer = _raw(port, head, [body[: len(body) // 2]])
        assert status == 408
        assert json.loads(answer)["error"].startswith("body: incomplete after 2 s (--read-timeout-s)")
        # too large by its Content-Length: refused before a byte of the body is read
        status, answer = _raw(port, b"POST /v1/plan/points HTTP/1.1\r\nHost: x\r\nContent-Type: "
                              b"application/x-npz\r\nContent-Length: 50000000\r\n\r\n")
        assert status == 413 and "exceeds the limit of 1048576 bytes" in json.loads(answer)["error"]
        # the client disconnects mid-upload, and mid-plan
        _raw(port, head, [body[:3000]], read=False)
        _raw(port, head, [body], read=False)
        client = GraspClient(url)
        plan = client.plan_points(cloud, collision=False)
        assert len(plan) == 5
        # the client reports a body over the server's limit as such, not as a lost connection
        with pytest.raises(RejectedError, match="413: body:"):
            client.plan_points(np.zeros((200_000, 3)))
        service = server.service
        _wait_until(lambda: service.queue.in_use == 0, "the abandoned plan to finish")
        assert len(client.plan_points(cloud, collision=False)) == 5
        text = client.request("GET", "/metrics")[1].decode()
        assert 'pcfgrasp_requests_total{endpoint="/v1/plan/points",status="disconnected"}' in text
        assert 'pcfgrasp_rejections_total{reason="read_timeout"} 1.0' in text


def test_client_retries_busy_answers_and_reports_refusals(planner, cloud) -> None:
    gate = GatedPlanner(planner)
    with _serving(ServiceSettings(queue_size=0), lambda: gate) as (url, _):
        results: dict[str, Any] = {}
        first = threading.Thread(
            target=lambda: results.__setitem__("first", GraspClient(url).plan_points(cloud)))
        first.start()
        assert gate.started.wait(30)
        with pytest.raises(BusyError, match="503: busy: 1 plan requests are queued or planning"):
            GraspClient(url, retries=0).plan_points(cloud)
        patient = GraspClient(url, retries=200, max_wait_s=0.05)
        third = threading.Thread(target=lambda: results.__setitem__("third", patient.plan_points(cloud)))
        third.start()
        _wait_until(lambda: patient.counts["busy"] >= 2, "the patient client to be refused and retry")
        gate.release.set()
        first.join(60)
        third.join(60)
        assert results["first"].document["grasps"] == results["third"].document["grasps"]
        assert patient.counts["retries"] >= 2 and patient.counts["connection_errors"] == 0
        ready = GraspClient(url).health()
        assert ready["ready"] is True and ready["queue"] == {"capacity": 1, "in_use": 0}
        with pytest.raises(RejectedError, match="400: points: expected shape"):
            GraspClient(url).plan_points(cloud[:, :2])
        with pytest.raises(RejectedError, match="404: Not Found: GET /nowhere"):
            GraspClient(url).request("GET", "/nowhere")
    # the server is gone: refused connections are retried, then reported
    lost = GraspClient(url, retries=2, backoff_s=0.01)
    with pytest.raises(UnavailableError, match="ConnectionRefusedError"):
        lost.plan_points(cloud)
    assert lost.counts["connection_errors"] == 3 and lost.counts["retries"] == 2


def test_shutdown_finishes_accepted_requests_and_refuses_new_ones(planner, cloud) -> None:
    gate = GatedPlanner(planner)
    with _serving(ServiceSettings(queue_size=2), lambda: gate) as (url, server):
        results: dict[str, Any] = {}

        def plan(key: str) -> None:
            try:
                results[key] = GraspClient(url, retries=0).plan_points(cloud)
            except Exception as exc:  # recorded for the assertions
                results[key] = exc

        threads = [threading.Thread(target=plan, args=(k,)) for k in ("a", "b")]
        for t in threads:
            t.start()
        _wait_until(lambda: server.service.queue.in_use == 2, "two accepted requests")
        server.handle_exit(signal.SIGTERM, None)
        _wait_until(lambda: server.service.draining, "the service to drain")
        plan("c")
        assert isinstance(results["c"], (BusyError, UnavailableError)), results["c"]
        gate.release.set()
        for t in threads:
            t.join(60)
        assert isinstance(results["a"], RemotePlan) and isinstance(results["b"], RemotePlan), results


# ------------------------------------------------------------------------------------------- the page


def _chromium() -> str | None:
    return next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None)


@pytest.mark.slow
def test_page_shows_the_latest_plan_in_a_headless_browser(planner, cloud, tmp_path) -> None:
    exe = _chromium()
    if exe is None:
        pytest.skip("no chromium on PATH (apt-get install chromium): the page's browser check is skipped")
    with _serving(ServiceSettings(), lambda: planner) as (url, _):
        plan = GraspClient(url).plan_points(cloud, collision=False)
        assert len(plan) == 5
        proc = subprocess.run(
            [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run",
             f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=5000", "--dump-dom",
             url + "/"],
            capture_output=True, text=True, timeout=180,
        )
    dom = proc.stdout
    assert "<title>pcfgrasp serve: latest plan</title>" in dom, (proc.returncode, proc.stderr[-2000:])
    assert "plan 1 of this server" in dom and "UNTRAINED" in dom
    body = dom.split('<table id="list">', 1)[1].split("</table>", 1)[0]
    rows = re.findall(r"<tr[^>]*><td>", body)  # filled in by the page's script: the JavaScript ran
    assert len(rows) == 5, body[:2000]


# ------------------------------------------------------------------------------------------- CLI, client


def test_client_imports_no_torch() -> None:
    code = ("import sys; import pcfgrasp.client; "
            "bad = [m for m in ('torch', 'fastapi', 'uvicorn', 'scipy', 'pcfgrasp.inference') "
            "if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_client_arguments_are_checked() -> None:
    with pytest.raises(ValueError, match="url: expected http://host:port"):
        GraspClient("127.0.0.1:8765")
    with pytest.raises(ValueError, match="retries: expected a non-negative integer"):
        GraspClient(retries=-1)
    with pytest.raises(ValueError, match="timeout: expected a positive number"):
        GraspClient(timeout=0)
    assert "s3cret" not in repr(GraspClient(token="s3cret"))
    with pytest.raises(ValueError, match="document: not a pcfgrasp-grasps document"):
        RemotePlan.from_document({"grasps": []})


def test_serve_without_the_extra_says_how_to_install(monkeypatch, capsys) -> None:
    from pcfgrasp.cli import main
    from pcfgrasp.service import cli as serve_cli

    monkeypatch.setattr(serve_cli, "REQUIRED",
                        ((("fastapi",), "fastapi"), (("no_such_module_x",), "uvicorn")))
    assert main(["serve"]) == 1
    err = capsys.readouterr().err.strip()
    assert err == 'pcfgrasp serve: error: missing uvicorn: pip install "pcfgrasp[serve]"'


def test_serve_refuses_bad_settings(tmp_path, capsys) -> None:
    from pcfgrasp.cli import main

    empty = tmp_path / "token"
    empty.write_text("\n")
    for argv, message in ((["--token-file", str(empty)], "--token-file:"),
                          (["--token-file", str(tmp_path / "none")], "--token-file: no such file"),
                          (["--queue", "-1"], "--queue: expected a non-negative integer"),
                          (["--timeout-s", "0"], "--timeout-s: expected a positive number"),
                          (["--port", "70000"], "--port: expected 0-65535")):
        assert main(["serve", *argv]) == 2, argv
        assert message in capsys.readouterr().err, argv


def test_serve_exits_when_the_planner_fails_to_load(tmp_path, monkeypatch, capsys) -> None:
    from pcfgrasp.cli import main

    monkeypatch.setenv("PCFGRASP_WEIGHTS_DIR", str(tmp_path))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert main(["serve", "--port", str(port), "--weights", "nope", "--log-level", "critical"]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("pcfgrasp serve: error: the planner failed to load: ")
    assert "--allow-untrained" in err


@pytest.mark.slow
def test_serve_command_plans_and_stops_on_sigterm(tmp_path, cloud) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    token = tmp_path / "token"
    token.write_text("the-token\n")
    token.chmod(0o600)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PCFGRASP_WEIGHTS_DIR": str(tmp_path / "no_weights"),
           "PCFGRASP_NO_MALLOC_TUNING": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "pcfgrasp", "serve", "--port", str(port), "--allow-untrained", "--threads",
         "1", "--max-grasps", "3", "--no-collision", "--token-file", str(token), "--log-level", "warning"],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        client = GraspClient(f"http://127.0.0.1:{port}", token="the-token", retries=3)
        client.wait_ready(180)
        plan = client.plan_points(cloud)
        assert len(plan) == 3 and plan.info["untrained"] is True
        assert plan.info["config"]["collision"] is False and plan.info["config"]["threads"] == 1
        with pytest.raises(AuthError):
            GraspClient(f"http://127.0.0.1:{port}").plan_points(cloud)
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-3000:]
    assert "the-token" not in out + err


@pytest.mark.slow
def test_bench_serve_smoke(tmp_path, capsys) -> None:
    from pcfgrasp.cli import main

    out = tmp_path / "serve.json"
    assert main(["bench", "serve", "--phases", "load,shutdown", "--requests", "3", "--concurrency", "1,2",
                 "--random", "--points", "400", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert [r["clients"] for r in doc["load"]] == [1, 2]
    assert all(r["answered"] == r["requests"] == r["identical"] == 3 and r["lost"] == 0 for r in doc["load"])
    assert doc["shutdown"]["lost"] == 0 and doc["shutdown"]["exit_status"] == 0
    assert "plans/s" in capsys.readouterr().out
