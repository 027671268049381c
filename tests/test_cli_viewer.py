"""`pdsc view` and `pdsc study --meshcat/--html`: the viewer from the command line.

The exported scene is decoded and its traces compared with the runs' own
end-effector positions; the live viewer is checked to serve until Ctrl-C and
to leave no server behind.
"""

import base64
import re
import signal
import subprocess
import sys
import urllib.request

import numpy as np
import umsgpack

from browser import processes_left
from pdsc.model.kinematics import ee_positions
from pdsc.model.robot import load_robot


def pdsc(*args, **kw):
    return subprocess.run([sys.executable, "-m", "pdsc", *args], capture_output=True, text=True, timeout=600, **kw)


def scene_objects(html):
    commands = [umsgpack.unpackb(base64.b64decode(b64))
                for b64 in re.findall(r'data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"', html)]
    return [c for c in commands if c.get("type") == "set_object"]


def test_view_exports_the_runs_and_leaves_no_server(tmp_path, no_leftover_processes):
    html = tmp_path / "scene.html"
    proc = pdsc("view", "--contour", "zigzag", "--controller", "PDSC", "TDC-PD", "--t-end", "0.4",
                "--no-serve", "--html", str(html))
    assert proc.returncode == 0, proc.stderr
    assert re.search(r"Meshcat viewer: http://\S+", proc.stdout)
    assert f"static scene written to {html}" in proc.stdout
    text = html.read_text()
    paths = [o["path"] for o in scene_objects(text)]
    # One trace per controller, grouped under the contour.
    for label in ("PDSC", "TDC-PD"):
        assert any(f"zigzag/{label}" in p for p in paths), paths


def test_study_html_matches_the_logged_runs(tmp_path, no_leftover_processes):
    html = tmp_path / "study.html"
    out = tmp_path / "out"
    proc = pdsc("study", "--contour", "circle", "--controller", "PDSC", "--t-end", "0.3", "--jobs", "1",
                "--no-figures", "--out", str(out), "--html", str(html))
    assert proc.returncode == 0, proc.stderr
    run = np.load(out / "runs" / "circle_PDSC.npz")
    ee = ee_positions(load_robot(), run["theta"])
    trace = []
    for obj in scene_objects(html.read_text()):
        if "circle/PDSC" not in obj["path"]:
            continue
        for g in obj["object"].get("geometries", []):
            pos = g.get("data", {}).get("attributes", {}).get("position")
            if pos is not None:
                raw = pos["array"]
                trace.append(np.frombuffer(getattr(raw, "data", raw), dtype=np.float32).reshape(-1, 3))
    assert trace, "no trace of circle/PDSC in the exported scene"
    verts = np.concatenate(trace)
    # The trace is a tube of a few mm about the logged end-effector path: every vertex is
    # near a logged point, and the logged path's ends are covered.
    d = np.min(np.linalg.norm(verts[:, None, :] - ee[None, ::5, :], axis=-1), axis=1)
    assert d.max() < 0.02
    d_end = np.min(np.linalg.norm(verts - ee[-1], axis=1))
    assert d_end < 0.02


def test_study_meshcat_serves_until_ctrl_c(tmp_path, no_leftover_processes):
    proc = subprocess.Popen([sys.executable, "-m", "pdsc", "study", "--contour", "zigzag", "--controller", "PDSC",
                             "--t-end", "0.2", "--jobs", "1", "--no-figures", "--out", str(tmp_path / "o"),
                             "--meshcat"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = None
        lines = []
        for line in proc.stdout:
            lines.append(line)
            m = re.match(r"Meshcat viewer: (http://\S+)", line)
            url = url or (m.group(1) if m else None)
            if "Ctrl-C" in line:
                break
        assert url, "".join(lines)
        with urllib.request.urlopen(url, timeout=60) as reply:
            assert reply.status == 200
        assert (tmp_path / "o" / "summary.csv").is_file()   # results written before serving
        proc.send_signal(signal.SIGINT)
        rest, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, f"stdout:\n{''.join(lines)}{rest}\nstderr:\n{err}"
    assert rest.strip().splitlines()[0] == "Stopped."
    assert not processes_left(no_leftover_processes)
