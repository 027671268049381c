"""Meshcat visualisation: server life cycle, scene content, live drawing, and what a
real headless Chromium shows.

The browser tests render the scene with SwiftShader and look at the pixels: the
trace's colour must lie along the end-effector path projected with the
camera's frame (the projection is computed here, from the frame's bounds and
the window size, as three.js does it), and the arm's link colours along its
links at the pose it should be in. The end-effector positions are computed here
with Pinocchio independently of pdsc.viz.
"""

from __future__ import annotations

import base64
import os
import re
import signal
import socket
import subprocess
import sys
import textwrap
import time
import types
import urllib.error
import urllib.request
import uuid
import warnings

import numpy as np
import psutil
import pinocchio as pin
import pytest
import umsgpack
from matplotlib.colors import rgb_to_hsv
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from browser import TAG_VARIABLE, Chromium, processes_left, require_chromium, tagged_processes
from pdsc.errors import PdscError
from pdsc.model.robot import load_robot
from pdsc.viz import (CameraView, LiveDrawing, MeshcatScene, MeshcatServer, MeshcatServerError, MeshcatTrace,
                      SceneStyle, serve_until_interrupt, study_observers, tube_mesh)
from pdsc.viz.geometry import parse_color
from pdsc.viz.server import network_exposure

W, H = 800, 600
# Every test here checks that it leaves no server or browser process behind (conftest.py).
pytestmark = pytest.mark.usefixtures("no_leftover_processes")
#: The colours of PDSC, TDC-PD and PSC, in the figures and the viewer alike (pdsc.plotting.COLORS).
RED, PURPLE, CYAN = "#d62728", "#9467bd", "#17becf"


# ---------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def chromium():
    exe = require_chromium()
    tag = uuid.uuid4().hex
    browser = Chromium(W, H, executable=exe, env={**os.environ, TAG_VARIABLE: tag}).start()
    yield browser
    browser.close()
    assert not processes_left(tag), "Chromium processes left behind"


@pytest.fixture(scope="module")
def robot():
    return load_robot()


def ee_path(robot, theta):
    """End-effector positions of rows of joint angles (own Pinocchio data)."""
    data = robot.model.createData()
    out = []
    for th in theta:
        pin.forwardKinematics(robot.model, data, pin.integrate(robot.model, pin.neutral(robot.model), th))
        pin.updateFramePlacements(robot.model, data)
        out.append(data.oMf[robot.ee_frame_id].translation.copy())
    return np.array(out)


def joint_origins(robot, theta):
    data = robot.model.createData()
    q = pin.integrate(robot.model, pin.neutral(robot.model), theta)
    pin.forwardKinematics(robot.model, data, q)
    pin.updateFramePlacements(robot.model, data)
    return [data.oMi[j].translation.copy() for j in range(1, robot.model.njoints)] + [
        data.oMf[robot.ee_frame_id].translation.copy()]


def synthetic_run(offset=(0.0, 0.0, 0.0), duration=2.0):
    """A smooth sweep of the three joints, logged at 1 kHz."""
    t = np.linspace(0.0, duration, int(round(duration * 1000)) + 1)
    s = 0.5 * (1.0 - np.cos(np.pi * t / duration))
    start, end = np.array([-0.3, 1.8, 0.6]), np.array([0.9, 0.6, 1.6])
    theta = start + np.outer(s, end - start) + np.asarray(offset)
    return t, theta


def feed(observer, t, theta, lo, hi, chunk=10):
    for i in range(lo, hi, chunk):
        j = min(i + chunk, hi)
        observer.on_log(t[i:j], theta[i:j])


# ---------------------------------------------------------------------- pixels
def project(frame, points, width=W, height=H):
    """Pixel coordinates (column, row) of world points under an orthographic frame.

    three.js keeps the frustum's left, bottom and top and sets right from the
    window's aspect ratio, as Meshcat's viewer does on every resize.
    """
    right_axis, up_axis = np.asarray(frame.right_axis), np.asarray(frame.up_axis)
    a, b = points @ right_axis, points @ up_axis
    right = frame.left + width * (frame.top - frame.bottom) / height
    u = (a - frame.left) / (right - frame.left) * width
    v = (frame.top - b) / (frame.top - frame.bottom) * height
    return np.column_stack([u, v])


def color_mask(image, hex_color, tol=40):
    rgb = np.array([int(hex_color[i:i + 2], 16) for i in (1, 3, 5)])
    return np.all(np.abs(image.astype(int) - rgb) <= tol, axis=-1)


def hue_mask(image, rgb, tol_deg=14.0):
    """Pixels of a lit surface of colour ``rgb``: same hue, well saturated, not dark."""
    hsv = rgb_to_hsv(image / 255.0)
    target = rgb_to_hsv(np.asarray(rgb, dtype=float)[None, None, :])[0, 0]
    dh = np.abs(hsv[..., 0] - target[0])
    dh = np.minimum(dh, 1.0 - dh) * 360.0
    return (dh <= tol_deg) & (hsv[..., 1] > 0.35) & (hsv[..., 2] > 0.25)


def pixels(mask):
    rows, cols = np.nonzero(mask)
    return np.column_stack([cols, rows]).astype(float)


def coverage(mask, uv, radius=4.0):
    """Fraction of the projected points that have a mask pixel within ``radius`` px."""
    px = pixels(mask)
    if len(px) == 0:
        return 0.0
    d, _ = cKDTree(px).query(uv)
    return float(np.mean(d <= radius))


def stray(mask, uv, radius):
    """Mask pixels farther than ``radius`` px from every projected point."""
    px = pixels(mask)
    if len(px) == 0:
        return px
    d, _ = cKDTree(uv).query(px)
    return px[d > radius]


def along(points, n=200):
    """``n`` points evenly spaced along a polyline (logged samples bunch up where the arm is slow)."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    return np.column_stack([np.interp(np.linspace(0, s[-1], n), s, points[:, k]) for k in range(3)])


def unoccluded(uv, robot, frame, theta, clearance=14.0):
    """Those of the projected points that the arm, drawn at ``theta``, does not cover."""
    origins = project(frame, np.array(joint_origins(robot, theta)))
    far = np.ones(len(uv), dtype=bool)
    for a, b in zip(origins[:-1], origins[1:]):
        ab = b - a
        s = np.clip(((uv - a) @ ab) / (ab @ ab), 0.0, 1.0)
        far &= np.linalg.norm(uv - (a + s[:, None] * ab), axis=1) > clearance
    return uv[far]


def link_colors(robot):
    """Link name -> RGB of its (first, link-coloured) URDF visual."""
    out = {}
    for g in robot.visual_model.geometryObjects:
        link = robot.model.frames[g.parentFrame].name
        rgb = np.asarray(g.meshColor[:3])
        if link.startswith("link") and link not in out and np.ptp(rgb) > 0.3:
            out[link] = rgb
    return out


def link_coverage(image, robot, frame, theta):
    """For each link, the fraction of points along its middle that show its colour."""
    origins = joint_origins(robot, theta)
    colors = link_colors(robot)
    out = {}
    for i, name in enumerate(sorted(colors)):
        a, b = origins[i], origins[i + 1]
        points = a + np.outer(np.linspace(0.25, 0.75, 25), b - a)
        out[name] = coverage(hue_mask(image, colors[name]), project(frame, points), radius=3.0)
    return out


# ---------------------------------------------------------------------- JS probes
def trace_meshes(label):
    """JS: number of trace meshes of a run in the page's scene (-1 while absent)."""
    return ("(() => { let n = viewer.scene_tree; for (const p of ['meshcat', 'pdsc', 'runs', %r, 'trace']) "
            "{ n = n.children[p]; if (!n) return -1; } let c = 0; "
            "n.object.traverse(o => { if (o.isMesh) c += 1; }); return c; })()" % label)


def show(browser, url, label, pieces, probe=None):
    """Load ``url`` and wait until a run's trace has ``pieces`` meshes and is rendered."""
    browser.navigate(url)
    return wait_pieces(browser, label, pieces, probe)


def wait_pieces(browser, label, pieces, probe=None):
    expr = trace_meshes(label)
    if probe is not None:
        expr = expr.replace("viewer.", probe + ".")
    browser.wait_for(f"{expr} === {pieces}")
    browser.next_frames()


def track(clip, name):
    """Key times and values of a track of an animation clip (flat arrays or typed arrays)."""
    (tr,) = [tr for tr in clip["tracks"] if tr["name"] == name]
    times, values = (np.frombuffer(x.data, dtype=np.float32) if isinstance(x, umsgpack.Ext) else np.asarray(x)
                     for x in (tr["times"], tr["values"]))
    values = values.reshape(len(times), -1)
    return times, values[:, 0] if values.shape[1] == 1 else values


def scene_commands(html):
    """The Meshcat commands embedded in a static HTML export, decoded."""
    return [umsgpack.unpackb(base64.b64decode(b64))
            for b64 in re.findall(r'data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"', html)]


# ---------------------------------------------------------------------- server
def http_ok(url, timeout=60.0):
    """The viewer page answers (a generous timeout: a loaded machine serves slowly, a closed port refuses at once)."""
    try:
        with urllib.request.urlopen(url, timeout=timeout) as reply:
            return reply.status == 200 and b"MeshCat" in reply.read()
    except (urllib.error.URLError, ConnectionError, socket.timeout):
        return False


def assert_released(url, tag):
    """The port of ``url`` is no longer held by a process of the test tagged ``tag`` (this one or a
    tagged one). Whether something else serves there is not asked: on a machine shared with
    other sessions, their Meshcat servers take ports of the same range, some from processes
    this one cannot see."""
    port = int(url.split(":")[2].split("/")[0])
    listeners = {c.pid for c in psutil.net_connections("tcp") if c.status == "LISTEN" and c.laddr.port == port}
    ours = {os.getpid(), *(pid for pid, _ in tagged_processes(tag))}
    assert not listeners & ours


def test_server_starts_serves_and_stops(no_leftover_processes):
    with MeshcatServer() as server:
        assert server.running
        assert re.fullmatch(r"tcp://127\.0\.0\.1:\d+", server.zmq_url)
        assert http_ok(server.web_url)
        assert [pid for pid, _ in tagged_processes(no_leftover_processes)] == [server.pid]
        url, log = server.web_url, server.log_path
        assert log.is_file()
    assert not server.running and server.pid is None and not log.exists()
    assert tagged_processes(no_leftover_processes) == []
    assert_released(url, no_leftover_processes)


def test_leftover_check_sees_a_running_server(no_leftover_processes):
    server = MeshcatServer().start()
    try:
        assert server.pid in [pid for pid, _ in tagged_processes(no_leftover_processes)]
    finally:
        server.stop()
    assert server.pid not in [pid for pid, _ in tagged_processes(no_leftover_processes)]


def test_a_taken_address_is_an_error_and_taken_ports_are_reported():
    with MeshcatServer() as first:
        with pytest.raises(MeshcatServerError, match=re.escape(first.zmq_url)):
            MeshcatServer(zmq_url=first.zmq_url).start()
        web_port = int(first.web_url.rsplit(":", 1)[1].split("/")[0])
        with pytest.warns(RuntimeWarning, match="in use"):
            second = MeshcatServer().start()
        try:
            assert web_port in second.displaced_ports
            assert second.web_url != first.web_url and http_ok(second.web_url)
        finally:
            second.stop()


def test_server_exits_when_its_parent_dies(no_leftover_processes):
    code = textwrap.dedent("""
        import os, time
        from pdsc.viz import MeshcatServer
        server = MeshcatServer().start()
        print(server.pid, server.log_path, flush=True)
        os._exit(0)   # no atexit handlers: as if killed
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    pid, log = out.stdout.split()
    deadline = time.monotonic() + 120
    while int(pid) in [p for p, _ in tagged_processes(no_leftover_processes)] and time.monotonic() < deadline:
        time.sleep(0.1)
    assert int(pid) not in [p for p, _ in tagged_processes(no_leftover_processes)]
    assert not os.path.exists(log)


def test_scene_reuses_a_server_and_stops_only_its_own(robot):
    with MeshcatServer() as server:
        scene = MeshcatScene(zmq_url=server.zmq_url)
        assert scene.url == server.web_url
        scene.add_run(robot, ee_path(robot, synthetic_run()[1][::100]), "A")
        scene.close()
        assert server.running
        with MeshcatScene(server=server, clear=False) as again:
            assert again.url == server.web_url
            html = again.static_html()
        assert "pdsc/runs/A/desired" in str([c.get("path") for c in scene_commands(html)])
        with MeshcatScene(server=server) as cleared:
            assert "pdsc/runs/A" not in str([c.get("path") for c in scene_commands(cleared.static_html())])
        assert server.running
    own = MeshcatScene()
    assert own.server.running
    own.close()
    assert not own.server.running


def test_a_missing_or_dead_server_is_a_clear_error(robot):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(MeshcatServerError, match=f"no meshcat server answers at tcp://127.0.0.1:{port}"):
        MeshcatScene(zmq_url=f"tcp://127.0.0.1:{port}", timeout=0.5)
    scene = MeshcatScene(timeout=0.5)
    url = scene.zmq_url
    scene.server.stop()
    with pytest.raises(MeshcatServerError, match=f"the meshcat server at {re.escape(url)} does not answer"):
        scene.add_run(robot, np.zeros((2, 3)) + [[0.5, 0, 0.2]], "A")
    scene.close()


def test_serve_until_interrupt_prints_the_url_and_stops_on_ctrl_c(no_leftover_processes):
    code = textwrap.dedent("""
        from pdsc.model.robot import load_robot
        from pdsc.viz import MeshcatScene, serve_until_interrupt
        scene = MeshcatScene()
        scene.add_run(load_robot(), [[0.5, 0, 0.2], [0.6, 0, 0.3]], "PDSC")
        print("returned", serve_until_interrupt(scene, poll_interval=0.05), flush=True)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stdout.readline()
        url = re.fullmatch(r"Meshcat viewer: (http://\S+)\n", first).group(1)
        assert proc.stdout.readline() == f"  PDSC: {RED}\n"
        assert "Ctrl-C" in proc.stdout.readline()
        assert http_ok(url)
        assert len(tagged_processes(no_leftover_processes)) == 2   # the script and its server
        proc.send_signal(signal.SIGINT)
        rest, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert rest.splitlines() == ["Stopped.", "returned True"]
    assert_released(url, no_leftover_processes)


def _listening(pid):
    """(ip, port) of the TCP sockets the process listens on."""
    import psutil
    return {(c.laddr.ip, c.laddr.port) for c in psutil.Process(pid).net_connections(kind="tcp")
            if c.status == psutil.CONN_LISTEN}


def _port(url):
    return int(re.search(r":(\d+)/", url).group(1))


def test_server_listens_on_loopback_only_by_default(no_leftover_processes):
    with MeshcatServer() as server:
        listening = _listening(server.pid)
        zmq_port = int(server.zmq_url.rsplit(":", 1)[1])
        assert listening == {("127.0.0.1", _port(server.web_url)), ("127.0.0.1", zmq_port)}, listening
        assert server.web_url.startswith("http://127.0.0.1:")


def test_another_loopback_host_is_used_for_the_web_page_only(no_leftover_processes):
    # 127.0.0.2 is loopback too (127/8): the test exposes nothing, but the address is not the default one.
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # loopback: no warning
        server = MeshcatServer(host="127.0.0.2")
        try:
            server.start()
            zmq_port = int(server.zmq_url.rsplit(":", 1)[1])
            assert _listening(server.pid) == {("127.0.0.2", _port(server.web_url)), ("127.0.0.1", zmq_port)}
            assert server.web_url.startswith("http://127.0.0.2:") and http_ok(server.web_url)
        finally:
            server.stop()


@pytest.mark.parametrize("host, exposure", [("127.0.0.1", None), ("127.0.0.2", None), ("localhost", None),
                                            ("::1", None), ("0.0.0.0", "every network interface"),
                                            ("::", "every network interface"), ("", "every network interface"),
                                            ("192.0.2.7", "192.0.2.7")])
def test_which_hosts_share_the_viewer_with_the_network(host, exposure):
    """The decision to warn (nothing is bound here: tests listen on loopback only)."""
    assert network_exposure(host) == exposure


@pytest.mark.parametrize("host, message", [("no-such-host.invalid", "not an address"),
                                           ("192.0.2.1", "cannot listen there")])
def test_a_host_this_machine_cannot_listen_on_is_refused_at_once(host, message):
    t0 = time.monotonic()
    with pytest.raises(MeshcatServerError, match=f"host '{re.escape(host)}': {message}"):
        MeshcatServer(host=host).start()
    assert time.monotonic() - t0 < 10   # not a walk over a thousand "ports in use"


class _InterruptedWrite:
    """A stream whose write of the Ctrl-C prompt is interrupted, as when SIGINT lands inside print()."""

    def __init__(self):
        self.text = ""

    def write(self, text):
        self.text += text
        if "Ctrl-C" in text:
            raise KeyboardInterrupt

    def flush(self):
        pass


def test_ctrl_c_while_the_prompt_is_written_still_stops_the_viewer(robot, no_leftover_processes):
    scene = MeshcatScene()
    stream = _InterruptedWrite()
    assert serve_until_interrupt(scene, stream=stream) is True
    assert stream.text.endswith("Stopped.\n")
    assert tagged_processes(no_leftover_processes) == []


def test_missing_browser_skips_but_fails_under_ci(monkeypatch, tmp_path):
    missing = tmp_path / "no-chromium"
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception, match="headless Chromium not found at .*no-chromium"):
        require_chromium(missing)
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="CI=true but headless Chromium not found"):
        require_chromium(missing)


def test_a_browser_that_fails_to_start_leaves_nothing(tmp_path):
    fake = tmp_path / "chromium"
    fake.write_text("#!/bin/sh\necho 'no display' >&2\nsleep 0.2\nexit 3\n")
    fake.chmod(0o755)
    with pytest.raises(RuntimeError, match="no display"):
        Chromium(executable=fake, timeout=10).start()


# ---------------------------------------------------------------------- geometry and camera
def test_tube_mesh_surrounds_the_polyline_at_its_radius():
    s = np.linspace(0, 1, 40)
    points = np.column_stack([np.cos(3 * s), 0.2 * s, np.sin(3 * s)])
    points = np.vstack([points[:10], points[9:10], points[10:]])     # a repeated point is dropped
    vertices, faces = tube_mesh(points, 0.01, sides=6, normal_hint=(0, 1, 0))
    assert vertices.shape == (40 * 6, 3) and faces.shape == (2 * 39 * 6, 3)
    assert faces.max() == len(vertices) - 1
    rings = vertices.reshape(40, 6, 3).astype(float)
    centre = np.unique(points, axis=0, return_index=True)[1]
    centre = points[np.sort(centre)]
    np.testing.assert_allclose(np.linalg.norm(rings - centre[:, None, :], axis=-1), 0.01, rtol=1e-5)
    tangent = np.gradient(centre, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    # Rings are normal to the curve (within the central-difference tangent's error).
    assert np.max(np.abs(np.einsum("ijk,ik->ij", rings - centre[:, None, :], tangent))) < 1e-3
    # A tangent along the hint still gets a ring.
    v, _ = tube_mesh([[0, 0, 0], [0, 1, 0], [0, 2, 0]], 0.1, sides=4, normal_hint=(0, 1, 0))
    np.testing.assert_allclose(np.linalg.norm(v.reshape(3, 4, 3)[:, :, [0, 2]], axis=-1), 0.1, rtol=1e-6)
    assert tube_mesh([[1, 2, 3], [1, 2, 3]], 0.1) == (None, None)


def test_camera_faces_the_arm_plane_and_frames_the_points():
    points = np.array([[0.5, 0.0, 0.1], [0.9, 0.0, 0.4], [0.0, 0.0, 0.0], [0.7, 0.0, 0.7]])
    frame = CameraView().fit(points)
    np.testing.assert_allclose(frame.right_axis, [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(frame.up_axis, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(frame.position / np.linalg.norm(frame.position), [0, -1, 0], atol=1e-12)
    uv = project(frame, points)
    assert np.all((uv > 0) & (uv < [W, H]))
    assert (frame.right - frame.left) / (frame.top - frame.bottom) == pytest.approx(4 / 3)
    # The camera's parent is rotated by +90 deg about x: local -> world is Rx(90).
    rx = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    np.testing.assert_allclose(rx @ frame.local_position(), frame.position, atol=1e-12)
    # Perspective: every point inside the field of view of a camera aimed at the origin.
    view = CameraView(projection="perspective", view_from=(1, -1, 0.5), fov=40)
    persp = view.fit(points)
    forward = -persp.position / np.linalg.norm(persp.position)
    right, up = np.asarray(persp.right_axis), np.asarray(persp.up_axis)
    rel = points - persp.position
    depth = rel @ forward
    assert np.all(depth > 0)
    t = np.tan(np.radians(40) / 2)
    assert np.all(np.abs(rel @ up) / depth <= t) and np.all(np.abs(rel @ right) / depth <= t * 4 / 3)


@pytest.mark.parametrize("kwargs, message", [
    ({"projection": "fisheye"}, "projection 'fisheye'"),
    ({"view_from": (0, 0, 2)}, r"view_from \(0, 0, 2\) is vertical"),
    ({"bounds": (1, 0, 0, 1)}, "left < right"),
])
def test_bad_camera_is_refused(kwargs, message):
    with pytest.raises(PdscError, match=message):
        CameraView(**kwargs)


def test_bad_style_and_colours_are_refused():
    with pytest.raises(PdscError, match="palette colour 'reddish'"):
        SceneStyle(palette=("reddish",))
    with pytest.raises(PdscError, match="colour of 'PDSC' 300"):
        SceneStyle(colors={"PDSC": 300.0})
    with pytest.raises(PdscError, match="trace_stride 0"):
        SceneStyle(trace_stride=0)
    assert parse_color("#D62728") == 0xD62728 == parse_color((214 / 255, 39 / 255, 40 / 255))
    with pytest.raises(PdscError, match="redraw_every 0"):
        LiveDrawing(redraw_every=0)


def test_bad_run_input_names_what_is_wrong(robot):
    with MeshcatScene() as scene:
        observer = MeshcatTrace(scene)
        with pytest.raises(PdscError, match="on_log called before on_start"):
            observer.on_log([0.0], [[0.0, 0.0, 0.0]])
        with pytest.raises(PdscError, match="label 'PD/SC' contains '/'"):
            observer.on_start(robot, [[0.5, 0, 0.2], [0.6, 0, 0.3]], "PD/SC")
        with pytest.raises(PdscError, match=r"desired path of run 'A' must be an \(N, 3\) array.*\(4,\)"):
            observer.on_start(robot, [0.5, 0, 0.2, 1], "A")
        with pytest.raises(PdscError, match=r"non-finite point at row 1"):
            observer.on_start(robot, [[0.5, 0, 0.2], [np.nan, 0, 0.3]], "A")
        observer.on_start(robot, [[0.5, 0, 0.2], [0.6, 0, 0.3]], "A")
        with pytest.raises(PdscError, match=r"joint angles must be a \(k, 3\) array for planar_3r, got shape \(1, 2\)"):
            scene.extend_trace("A", [[0.0, 0.0]])
        with pytest.raises(PdscError, match=r"on_log got 2 times and joint angles of shape \(1, 3\)"):
            observer.on_log([0.0, 0.001], [[0.0, 0.0, 0.0]])
        with pytest.raises(PdscError, match=r"no run 'B' in the scene \(runs: A\)"):
            scene.extend_trace("B", [[0.0, 0.0, 0.0]])
        with pytest.raises(PdscError, match="3 log times but 2 rows"):
            observer.on_finish([0, 1, 2], np.zeros((2, 3)))


# ---------------------------------------------------------------------- live drawing policy
class RecordingScene:
    """Stands in for a MeshcatScene to see what the observer hands over, and when."""

    def __init__(self):
        self.calls = []

    def add_run(self, robot, desired, label, group=None):
        self.calls.append(("add", label))
        return types.SimpleNamespace(key=label)

    def extend_trace(self, label, theta):
        self.calls.append(("extend", np.array(theta)))

    def finish_run(self, label, t, theta):
        self.calls.append(("finish", len(t)))


class FakeClock:
    def __init__(self):
        self.now = 0.0
        self.slept = []

    def __call__(self):
        return self.now

    def sleep(self, dt):
        self.slept.append(dt)
        self.now += dt


def test_live_redraws_are_throttled_and_lose_no_sample(robot):
    t, theta = synthetic_run(duration=1.0)
    for live, expected in [(LiveDrawing(redraw_interval=0.05), 1000 // 50),
                           (LiveDrawing(redraw_interval=None, redraw_every=100), 1000 // 100),
                           (LiveDrawing(redraw_interval=None), 1000)]:
        scene, clock = RecordingScene(), FakeClock()
        observer = MeshcatTrace(scene, live, clock=clock, sleep=clock.sleep)
        observer.on_start(robot, np.zeros((2, 3)), "A")
        for i in range(1, len(t)):                  # one sample per call, 1 ms of wall time each
            clock.now += 0.001
            observer.on_log(t[i:i + 1], theta[i:i + 1])
        drawn = [c[1] for c in scene.calls if c[0] == "extend"]
        assert observer.redraws == len(drawn)
        assert abs(len(drawn) - expected) <= 1, (live, len(drawn))
        observer.flush()
        np.testing.assert_array_equal(np.vstack([c[1] for c in scene.calls if c[0] == "extend"]), theta[1:])
        assert clock.slept == []


def test_realtime_pacing_holds_the_run_to_the_clock(robot):
    t, theta = synthetic_run(duration=0.5)
    scene, clock = RecordingScene(), FakeClock()
    observer = MeshcatTrace(scene, LiveDrawing(realtime=0.5), clock=clock, sleep=clock.sleep)
    observer.on_start(robot, np.zeros((2, 3)), "A")
    for i in range(0, len(t), 50):
        clock.now += 0.002                           # computing is far faster than real time
        observer.on_log(t[i:i + 50], theta[i:i + 50])
        # After each chunk the wall clock has reached (simulated time) / 0.5.
        assert clock.now == pytest.approx(t[min(i + 49, len(t) - 1)] / 0.5)
    observer.on_finish(t, theta)
    assert scene.calls[-1] == ("finish", len(t))


# ---------------------------------------------------------------------- scene state (server side)
def test_finished_run_redraws_the_whole_log_and_loads_a_growing_replay(robot):
    t, theta = synthetic_run()
    style = SceneStyle(trace_stride=5, replay_fps=20)
    with MeshcatScene(style=style) as scene:
        observer = MeshcatTrace(scene, LiveDrawing(redraw_interval=None, redraw_every=250))
        observer.on_start(robot, ee_path(robot, theta), "PDSC")
        feed(observer, t, theta, 0, 1000)
        run = scene.runs["PDSC"]
        assert run.pieces == 4 and not run.finished
        # Every 5th sample, and the last of each redraw so that the trace reaches the arm.
        drawn = np.union1d(np.arange(0, 1000, 5), [249, 499, 749, 999])
        np.testing.assert_allclose(run.points, ee_path(robot, theta[drawn]), atol=1e-12)
        # A diverged end: non-finite samples are left out of the drawing.
        theta_log = theta.copy()
        theta_log[-5:] = np.nan
        observer.on_finish(t, theta_log)
        assert run.finished
        valid = len(t) - 5
        kept = np.union1d(np.arange(0, valid, 5), [valid - 1])
        np.testing.assert_allclose(run.points, ee_path(robot, theta[kept]), atol=1e-12)
        n_frames = int(np.ceil(t[valid - 1] * 20)) + 1
        commands = scene_commands(scene.static_html())
    paths = [c["path"] for c in commands if c["type"] == "set_object"]
    assert not [p for p in paths if "/trace/live" in p]
    pieces = sorted(p for p in paths if "/pdsc/runs/PDSC/trace/" in p)
    assert len(pieces) == run.pieces == n_frames - 1     # one piece per frame interval
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    assert anim["options"]["play"] is False
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    assert {c["fps"] for c in clips.values()} == {20}
    # Pieces appear one after another as the replay goes.
    appear = []
    for p in pieces:
        times, shown = track(clips[p], ".visible")
        assert shown[-1] and not np.any(shown[:-1]) and np.all(np.diff(times) > 0)
        appear.append(times[-1])
    assert appear == sorted(appear) and appear[-1] == n_frames - 1 and appear[0] <= 1
    # The last link moves as the log says: its placement at each frame time.
    (path,) = [p for p in clips if p.endswith("/robot/visuals/" + robot.visual_model.geometryObjects[-1].name)]
    frames, position = track(clips[path], ".position")
    _, quaternion = track(clips[path], ".quaternion")
    np.testing.assert_array_equal(frames, np.arange(n_frames))
    data = robot.model.createData()
    gdata = robot.visual_model.createData()
    for k in range(0, n_frames, 7):
        tk = min(k / 20.0, t[valid - 1])
        th = np.array([np.interp(tk, t[:valid], theta[:valid, j]) for j in range(3)])
        pin.forwardKinematics(robot.model, data, robot.configuration(th))
        pin.updateGeometryPlacements(robot.model, data, robot.visual_model, gdata)
        placement = gdata.oMg[len(gdata.oMg) - 1]
        np.testing.assert_allclose(position[k], placement.translation, atol=1e-6)
        np.testing.assert_allclose(Rotation.from_quat(quaternion[k]).as_matrix(), placement.rotation, atol=1e-6)


def test_runs_get_their_own_colours_and_earlier_arms_are_hidden(robot):
    t, theta = synthetic_run(duration=0.5)
    with MeshcatScene(style=SceneStyle(colors={"TDC-PD": "#000080"})) as scene:
        observer = MeshcatTrace(scene)
        for label in ["PDSC", "TDC-PD", "PSC", "PDSC"]:
            observer.on_start(robot, ee_path(robot, theta[::50]), label)
            observer.on_log(t, theta)
            observer.on_finish(t, theta)
        assert scene.legend() == {"PDSC": RED, "TDC-PD": "#000080", "PSC": CYAN}
        commands = scene_commands(scene.static_html())
    hidden = {c["path"] for c in commands if c["type"] == "set_property" and c["property"] == "visible"
              and c["value"] is False and c["path"].endswith("/robot")}
    assert hidden == {"/meshcat/pdsc/runs/TDC-PD/robot", "/meshcat/pdsc/runs/PSC/robot"}
    colours = {c["path"].split("/")[4]: c["object"]["materials"][0]["color"] for c in commands
               if c["type"] == "set_object" and "/trace/" in c["path"]}
    assert colours == {"PDSC": 0xD62728, "TDC-PD": 0x000080, "PSC": 0x17BECF}


def test_a_study_draws_each_contour_as_a_group_with_one_colour_per_controller(robot):
    from pdsc.experiments.config import StudyConfig
    from pdsc.experiments.study import run_study

    config = StudyConfig(contours=("zigzag", "circle"), controllers=("PDSC", "TDC-PD"), t_end=0.3, jobs=1)
    out = []
    scene, observers_for = study_observers(MeshcatScene(), stream=_Lines(out))
    with scene:
        results = run_study(config, observers_for=observers_for)
        assert out == [f"Meshcat viewer: {scene.url}\n"]
        assert list(scene.runs) == ["zigzag/PDSC", "zigzag/TDC-PD", "circle/PDSC", "circle/TDC-PD"]
        assert scene.legend() == {"PDSC": RED, "TDC-PD": PURPLE}
        for case in results:
            run = scene.runs[f"{case.contour}/{case.controller}"]
            assert run.finished and run.pieces > 0
            theta = case.simulation.theta
            kept = np.union1d(np.arange(0, len(theta), scene.style.trace_stride), [len(theta) - 1])
            np.testing.assert_allclose(run.points, ee_path(robot, theta[kept]), atol=1e-9)
        commands = scene_commands(scene.static_html())
    visibility = [(c["path"], c["value"]) for c in commands
                  if c["type"] == "set_property" and c["property"] == "visible" and c["path"].count("/") == 4]
    assert visibility == [("/meshcat/pdsc/runs/zigzag", False)]
    animated = {a["path"].split("/")[4] for c in commands if c["type"] == "set_animation" for a in c["animations"]}
    assert animated == {"zigzag", "circle"}


class _Lines:
    """A write()-able that collects printed lines into a list."""

    def __init__(self, lines):
        self.lines, self._buffer = lines, ""

    def write(self, text):
        self._buffer += text
        while "\n" in self._buffer:
            line, self._buffer = self._buffer.split("\n", 1)
            self.lines.append(line + "\n")

    def flush(self):
        pass


# ---------------------------------------------------------------------- in the browser
@pytest.mark.browser
def test_exported_html_shows_the_traces_the_arm_and_the_replay(chromium, robot, tmp_path):
    t, theta = synthetic_run()
    t2, theta2 = synthetic_run(offset=(0.35, 0.0, 0.0))
    with MeshcatScene() as scene:
        observer = MeshcatTrace(scene)
        observer.on_start(robot, ee_path(robot, theta[::20]), "PDSC")
        feed(observer, t, theta, 0, len(t), chunk=50)
        observer.on_finish(t, theta)
        observer.on_start(robot, ee_path(robot, theta2[::20]), "TDC-PD")
        observer.on_log(t2, theta2)
        observer.on_finish(t2, theta2)
        html = scene.save_html(tmp_path / "scene.html")
        frame, pieces = scene.frame, scene.runs["TDC-PD"].pieces
    show(chromium, html.as_uri(), "TDC-PD", pieces)
    image = chromium.screenshot(tmp_path / "final.png")

    for label, th, color in [("PDSC", theta, RED), ("TDC-PD", theta2, PURPLE)]:
        mask = color_mask(image, color)
        uv = project(frame, along(ee_path(robot, th)))
        assert np.all((uv > 0) & (uv < [W, H])), "the path is not inside the picture"
        assert coverage(mask, unoccluded(uv, robot, frame, theta2[-1])) > 0.9, label
        # Nowhere else: at most a few anti-aliased pixels off the path.
        assert len(stray(mask, uv, radius=8.0)) < 10, label
    # The arm shown is the last run's, at its final pose; the first run's arm is hidden.
    assert min(link_coverage(image, robot, frame, theta2[-1]).values()) > 0.8
    assert max(link_coverage(image, robot, frame, theta[len(t) // 4]).values()) < 0.3

    # The replay, stopped half way: arm at mid-run, trace only on the first half.
    chromium.evaluate("viewer.animator.play(); viewer.animator.pause(); viewer.animator.seek(1.0); true")
    chromium.next_frames()
    image = chromium.screenshot(tmp_path / "replay.png")
    mask = color_mask(image, PURPLE)
    done, todo = along(ee_path(robot, theta2[:1000])), along(ee_path(robot, theta2[1100:]))
    assert coverage(mask, unoccluded(project(frame, done), robot, frame, theta2[1000])) > 0.9
    assert coverage(mask, project(frame, todo)) < 0.05
    assert min(link_coverage(image, robot, frame, theta2[1000]).values()) > 0.8


@pytest.mark.browser
def test_live_viewer_shows_the_trace_growing(chromium, robot, tmp_path):
    t, theta = synthetic_run()
    with MeshcatScene() as scene:
        observer = MeshcatTrace(scene, LiveDrawing(redraw_interval=None, redraw_every=100))
        observer.on_start(robot, ee_path(robot, theta[::20]), "PDSC")
        feed(observer, t, theta, 0, 800)
        show(chromium, scene.url, "PDSC", scene.runs["PDSC"].pieces)
        early = chromium.screenshot(tmp_path / "live_early.png")
        feed(observer, t, theta, 800, len(t))        # while the page is open
        observer.flush()
        wait_pieces(chromium, "PDSC", scene.runs["PDSC"].pieces)
        late = chromium.screenshot(tmp_path / "live_late.png")
        frame = scene.frame
        chromium.navigate("about:blank")

    first, rest = along(ee_path(robot, theta[:800])), along(ee_path(robot, theta[900:]))
    m_early, m_late = color_mask(early, RED), color_mask(late, RED)
    assert coverage(m_early, unoccluded(project(frame, first), robot, frame, theta[799])) > 0.9
    assert coverage(m_early, project(frame, rest)) < 0.05
    assert coverage(m_late, unoccluded(project(frame, rest), robot, frame, theta[-1])) > 0.9
    assert len(stray(m_late, project(frame, ee_path(robot, theta)), radius=8.0)) < 10
    assert m_late.sum() > 1.5 * m_early.sum()
    # The arm follows: at the last drawn sample each time.
    assert min(link_coverage(early, robot, frame, theta[799]).values()) > 0.8
    assert min(link_coverage(late, robot, frame, theta[-1]).values()) > 0.8


@pytest.mark.browser
def test_notebook_cells_live_and_static(chromium, robot, tmp_path):
    t, theta = synthetic_run(duration=1.0)
    with MeshcatScene() as scene:
        observer = MeshcatTrace(scene)
        observer.on_start(robot, ee_path(robot, theta[::20]), "PDSC")
        observer.on_log(t, theta)
        observer.on_finish(t, theta)
        live = scene.jupyter_cell(height=H).data
        static = scene.static_cell(height=H).data
        frame, pieces = scene.frame, scene.runs["PDSC"].pieces
    assert f'src="{scene.url}"' in live
    page = tmp_path / "notebook.html"
    page.write_text(f"<html><body style='margin:0'>{static}</body></html>")
    iframe = "document.querySelector('iframe').contentWindow.viewer"
    show(chromium, page.as_uri(), "PDSC", pieces, probe=iframe)
    image = chromium.screenshot(tmp_path / "static_cell.png")
    # The cell's iframe fills the page's width and H pixels of height.
    uv = unoccluded(project(frame, along(ee_path(robot, theta))), robot, frame, theta[-1])
    assert coverage(color_mask(image, RED), uv) > 0.9


@pytest.mark.browser
def test_meshes_of_an_example_robot_data_arm_are_drawn(chromium, tmp_path):
    ur5 = load_robot("ur5")
    t = np.linspace(0, 1, 1001)
    theta = np.zeros((len(t), 6))
    theta[:, 1] = -1.2 + 0.5 * t
    theta[:, 2] = 1.2
    with MeshcatScene() as scene:
        observer = MeshcatTrace(scene)
        observer.on_start(ur5, ee_path(ur5, theta[::20]), "PDSC")
        observer.on_log(t, theta)
        observer.on_finish(t, theta)
        commands = scene_commands(scene.static_html())
        html = scene.save_html(tmp_path / "ur5.html")
        frame, pieces = scene.frame, scene.runs["PDSC"].pieces
    meshes = [c for c in commands if c["type"] == "set_object" and "/robot/visuals/" in c["path"]]
    assert len(meshes) == ur5.visual_model.ngeoms
    assert all(c["object"]["object"]["type"] == "_meshfile_object" and c["object"]["object"]["format"] == "dae"
               for c in meshes)
    show(chromium, html.as_uri(), "PDSC", pieces)
    image = chromium.screenshot(tmp_path / "ur5.png")
    # Meshes are grey and blue-grey: dark, unsaturated pixels around each link's origin.
    hsv = rgb_to_hsv(image / 255.0)
    robotish = (hsv[..., 2] < 0.85) & ~color_mask(image, RED)
    origins = project(frame, np.array(joint_origins(ur5, theta[-1])[1:-1]))
    for u, v in origins:
        window = robotish[int(v) - 15:int(v) + 16, int(u) - 15:int(u) + 16]
        assert window.mean() > 0.3, (u, v)
    assert robotish.mean() > 0.03


# ---------------------------------------------------------------------- error magnification
def magnified_independently(actual, desired, factor):
    """desired_nearest + factor x (actual - desired_nearest), the nearest point taken on the
    desired polyline densified to 0.05 mm (a KD-tree, not pdsc.viz.geometry's projection)."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(desired, axis=0), axis=1))])
    dense = np.column_stack([np.interp(np.arange(0.0, s[-1], 5e-5), s, desired[:, k]) for k in range(3)])
    near = dense[cKDTree(dense).query(actual)[1]]
    return near + factor * (actual - near)


def test_magnify_moves_points_away_from_the_polyline_by_the_factor():
    from pdsc.viz.geometry import magnify
    line = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 1.0]])
    points = np.array([[0.5, 0.0, 0.002], [1.001, 0.0, 0.5], [1.2, 0.0, 1.1], [1.0, 0.0, 0.0]])
    np.testing.assert_allclose(magnify(points, line, 10.0),
                               [[0.5, 0.0, 0.02], [1.01, 0.0, 0.5], [3.0, 0.0, 2.0], [1.0, 0.0, 0.0]], atol=1e-12)
    np.testing.assert_array_equal(magnify(points, line, 1.0), points)
    with pytest.raises(PdscError, match="magnify 0 must be a finite number > 0"):
        SceneStyle(magnify=0)


LEGEND = (slice(0, 110), slice(0, 170))   # rows, columns of the picture the legend covers at most


@pytest.mark.browser
@pytest.mark.parametrize("factor", [50.0, 1.0])
def test_traces_are_apart_magnified_and_together_at_true_scale(chromium, robot, tmp_path, factor):
    """Two runs 0.002 rad apart on joint 1 (about 1.5 mm at the tip): at K = 50 their traces
    lie where desired + 50 x error puts them, apart; at K = 1 on top of each other."""
    from pdsc.viz import viewer_scene
    t, theta = synthetic_run()
    theta_b = theta + np.array([0.002, 0.0, 0.0])
    desired = ee_path(robot, theta[::5])
    with viewer_scene(factor) as scene:
        observer = MeshcatTrace(scene)
        observer.on_start(robot, desired, "PDSC")
        observer.on_finish(t, theta)
        observer.on_start(robot, desired, "TDC-PD")
        observer.on_finish(t, theta_b)
        html = scene.save_html(tmp_path / f"k{factor:g}.html")
        frame, pieces = scene.frame, scene.runs["TDC-PD"].pieces
    show(chromium, html.as_uri(), "TDC-PD", pieces)
    image = chromium.screenshot(tmp_path / f"k{factor:g}.png")

    # The legend: a swatch of each controller's colour in the top-left corner.
    for color in (RED, PURPLE):
        assert color_mask(image[LEGEND], color).sum() > 100, color
    red, purple = (color_mask(image, c) for c in (RED, PURPLE))
    for mask in (red, purple):
        mask[LEGEND] = False

    def visible(points):
        # The camera is close on the contour: the arm's links and joints are some 60 px wide.
        uv = unoccluded(project(frame, along(points)), robot, frame, theta_b[-1], clearance=40.0)
        return uv[~((uv[:, 1] < LEGEND[0].stop) & (uv[:, 0] < LEGEND[1].stop))]

    path_a = ee_path(robot, theta)
    drawn_b = magnified_independently(ee_path(robot, theta_b), desired, factor)
    uv_a, uv_b = visible(path_a), visible(drawn_b)
    # The camera frames the contour: it fills most of the picture.
    spread = np.ptp(project(frame, path_a), axis=0)
    assert spread[0] > 0.5 * W or spread[1] > 0.7 * H
    # A trace's pixels lie within its tube's radius (in pixels, plus anti-aliasing) of its path.
    tube = scene.style.trace_radius / ((frame.top - frame.bottom) / H) + 3.0
    assert coverage(purple, uv_b) > 0.9
    assert len(stray(purple, project(frame, along(drawn_b, 400)), radius=tube)) < 10
    if factor == 50.0:
        # Apart: each trace where its own magnified path is, not on the other's.
        assert np.median(cKDTree(uv_b).query(uv_a)[0]) > 4 * tube
        assert coverage(red, uv_a) > 0.9
        assert coverage(purple, uv_a) < 0.1 and coverage(red, uv_b) < 0.1
    else:
        # Together: each trace lies on the other's path, within a tube's width.
        assert coverage(red | purple, uv_a) > 0.9
        assert len(stray(purple, project(frame, along(path_a, 400)), radius=tube)) < 10
        assert len(stray(red, project(frame, along(drawn_b, 400)), radius=tube)) < 10


def test_magnify_option_reaches_the_viewer_scene(capsys):
    from pdsc.cli import build_parser, main
    from pdsc.cli._viewer import new_scene
    from pdsc.plotting import MAGNIFICATION
    assert build_parser().parse_args(["view"]).magnify == MAGNIFICATION == 50.0
    with new_scene(build_parser().parse_args(["view", "--magnify", "7"])) as scene:
        assert scene.style.magnify == 7.0 and scene.style.legend and scene.camera.fit_to == "contour"
    assert main(["view", "--magnify", "0"]) == 2
    assert "--magnify" in capsys.readouterr().err
