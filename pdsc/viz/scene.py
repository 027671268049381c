"""A Meshcat scene of robot runs: the arm, the desired contour and the actual trace.

Layout of the scene tree (under ``/meshcat/pdsc``)::

    runs/[<group>/]<label>/desired      the desired contour, a one-pixel line
    runs/[<group>/]<label>/trace/...    the end-effector trace, tube pieces in the label's colour
    runs/[<group>/]<label>/robot/...    the arm (Pinocchio's MeshcatVisualizer, URDF visuals)

A run is named by its label (the controller) and optionally a group (the
contour): the colour belongs to the label, so a controller has the same colour
on every contour. Each run has its own arm; starting a run hides the arms of
the earlier ones and the groups other than its own (all stay in the viewer's
scene tree, where they can be switched back on) and keeps the traces of its
group, so that controllers overlay. While a run goes,
:meth:`MeshcatScene.extend_trace` adds a piece of trace and moves the arm;
:meth:`MeshcatScene.finish_run` redraws the whole trace from the complete log,
in as many pieces as the replay animation needs to make it grow. The replay
animation of all finished runs is loaded when asked for (:meth:`MeshcatScene.replay`)
and before a static export, without playing there, so that the export shows
the final picture.
"""

from __future__ import annotations

import contextlib
import functools
import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import meshcat
import meshcat.geometry as mg
import meshcat.visualizer
import numpy as np
import pinocchio as pin
import umsgpack
import zmq
from meshcat.commands import CaptureImage
from pinocchio.visualize import MeshcatVisualizer

from pdsc.errors import PdscError
from pdsc.util.files import write_text
from pdsc.viz.camera import CameraFrame, CameraView
from pdsc.plotting import COLORS, PALETTE
from pdsc.viz.geometry import color_hex, color_rgb, magnify, parse_color, tube_mesh
from pdsc.viz.server import MeshcatServer, MeshcatServerError

__all__ = ["DEFAULT_PALETTE", "ROOT", "SceneStyle", "RunTrace", "MeshcatScene"]

#: Trace colours of labels other than the built-in controllers (whose colours are
#: :data:`pdsc.plotting.COLORS`): the figures' palette, so that a run has one colour in both.
DEFAULT_PALETTE = PALETTE

ROOT = "pdsc"


@dataclass(frozen=True)
class SceneStyle:
    """How runs are drawn.

    Parameters
    ----------
    trace_radius : float
        Radius of the trace tube (m).
    tube_sides : int
        Vertices per ring of the tube.
    trace_stride : int
        Draw every ``trace_stride``-th logged sample (the log is at 1 kHz; the last
        sample of each piece is always drawn, so the trace reaches the arm).
    desired_color : str
        Colour of the desired contour.
    palette : tuple of str
        Trace colours of the other labels, given in the order they first appear (cycled).
    colors : mapping of str to str
        Fixed colours for some labels, taking precedence over the built-in controllers'
        colours of the figures (:data:`pdsc.plotting.COLORS`) and the palette.
    background : str
        Background colour (Meshcat's default sky gradient hides light traces).
    show_grid, show_axes : bool
        Meshcat's ground grid and its world axes at the origin (whose red x axis
        would look like a trace).
    replay_fps : int
        Frames per second of the replay animation.
    replay_speed : float
        Simulated seconds per second of replay.
    max_replay_segments : int
        Most pieces a finished trace is split into for the replay to grow it.
    magnify : float
        Each trace is drawn as desired + ``magnify`` x (actual - desired), the desired
        point being the nearest of the run's desired contour (as in the path figures
        of :mod:`pdsc.plotting`); 1 draws it where the end effector was. The arm is
        always drawn as it moved.
    legend : bool
        Draw the legend (desired contour and each label's colour) in the top-left
        corner of the picture (:mod:`pdsc.viz.legend`).
    """

    trace_radius: float = 0.005
    tube_sides: int = 8
    trace_stride: int = 4
    desired_color: str = "#1a1a1a"
    palette: tuple[str, ...] = DEFAULT_PALETTE
    colors: Mapping[str, str] = field(default_factory=dict)
    background: str = "#ffffff"
    show_grid: bool = True
    show_axes: bool = False
    replay_fps: int = 30
    replay_speed: float = 1.0
    max_replay_segments: int = 60
    magnify: float = 1.0
    legend: bool = False

    def __post_init__(self):
        if not self.trace_radius > 0:
            raise PdscError(f"trace_radius {self.trace_radius!r} must be > 0")
        if int(self.tube_sides) < 3:
            raise PdscError(f"tube_sides {self.tube_sides!r} must be >= 3")
        if int(self.trace_stride) < 1:
            raise PdscError(f"trace_stride {self.trace_stride!r} must be >= 1")
        if not self.palette:
            raise PdscError("the trace palette is empty")
        for c in self.palette:
            parse_color(c, "palette colour")
        for label, c in self.colors.items():
            parse_color(c, f"colour of {label!r}")
        parse_color(self.desired_color, "desired_color")
        parse_color(self.background, "background")
        if int(self.replay_fps) < 1:
            raise PdscError(f"replay_fps {self.replay_fps!r} must be >= 1")
        if not self.replay_speed > 0:
            raise PdscError(f"replay_speed {self.replay_speed!r} must be > 0")
        if int(self.max_replay_segments) < 1:
            raise PdscError(f"max_replay_segments {self.max_replay_segments!r} must be >= 1")
        if not (np.isfinite(self.magnify) and self.magnify > 0):
            raise PdscError(f"magnify {self.magnify!r} must be a finite number > 0")


@dataclass
class RunTrace:
    """What the scene holds of one run (read it; the scene updates it).

    Attributes
    ----------
    label : str
    group : str or None
    color : str
        ``"#rrggbb"`` of its trace.
    robot : pdsc.model.robot.Robot
    desired : (N, 3) array
        The desired contour, world frame.
    points : (n, 3) array
        End-effector positions drawn so far (as they were; the trace shows them
        magnified by ``SceneStyle.magnify``).
    pieces : int
        Number of trace meshes in the scene now.
    finished : bool
        Whether :meth:`MeshcatScene.finish_run` has drawn the complete log.
    """

    label: str
    group: str | None
    color: str
    robot: object = field(repr=False)
    desired: np.ndarray = field(repr=False)
    points: np.ndarray = field(repr=False)
    pieces: int = 0
    finished: bool = False
    _visualizer: object = field(default=None, repr=False)
    _data: object = field(default=None, repr=False)
    _visual_data: object = field(default=None, repr=False)
    _seen: int = field(default=0, repr=False)
    _tracks: dict = field(default_factory=dict, repr=False)

    @property
    def key(self) -> str:
        """The run's name in :attr:`MeshcatScene.runs`: ``label`` or ``group/label``."""
        return self.label if self.group is None else f"{self.group}/{self.label}"

    @property
    def path(self) -> str:
        return f"{ROOT}/runs/{self.key}"


def _talks_to_server(method=None, *, wait=True):
    """Decorate a method that sends commands: collect the replies the server owes
    (from earlier calls) first, and with ``wait`` also those of this call, so that
    the server has them all when it returns. Without ``wait`` (the calls made many
    times during a run) the server works through them while the simulation goes
    on. ZMQ time-outs (a dead or hung server) become an error naming the server."""
    if method is None:
        return functools.partial(_talks_to_server, wait=wait)

    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        try:
            self._window.sync()
            result = method(self, *args, **kwargs)
            if wait:
                self._window.sync()
            return result
        except zmq.ZMQError as exc:
            raise MeshcatServerError(
                f"the meshcat server at {self.zmq_url} does not answer ({exc}); was it stopped?") from None

    return wrapper


class _Window(meshcat.visualizer.ViewerWindow):
    """meshcat's ViewerWindow, pipelined, with time-outs and a working close().

    Upstream's REQ socket waits for the server's "ok" after every command: drawing
    the arm (one command per visual) then costs a round trip between processes per
    link. A DEALER socket talks to the server's REP socket just as well (with the
    empty delimiter frame REP expects) and lets commands go out back to back; the
    replies are collected by :meth:`sync`, at the latest when ``max_in_flight``
    are pending. Every send and receive gives up after ``timeout_ms``, where
    upstream would hang forever on a dead server.
    """

    def __init__(self, zmq_url, timeout_ms, max_in_flight=64):
        self._timeout_ms = int(timeout_ms)
        self._max_in_flight = int(max_in_flight)
        self._in_flight = 0
        self.zmq_socket = None
        # The upstream constructor prints the URL; pdsc prints it where it is wanted.
        with contextlib.redirect_stdout(io.StringIO()):
            super().__init__(zmq_url=zmq_url, start_server=False, server_args=[])

    def connect_zmq(self):
        if self.zmq_socket is not None:
            self.zmq_socket.close(linger=0)
        sock = self.context.socket(zmq.DEALER)
        sock.setsockopt(zmq.RCVTIMEO, self._timeout_ms)
        sock.setsockopt(zmq.SNDTIMEO, self._timeout_ms)
        sock.setsockopt(zmq.LINGER, 0)
        sock.connect(self.zmq_url)
        self.zmq_socket = sock
        self._in_flight = 0

    def send(self, command):
        data = command.lower()
        self.zmq_socket.send_multipart([b"", data["type"].encode("utf-8"), data["path"].encode("utf-8"),
                                        umsgpack.packb(data)])
        self._in_flight += 1
        if self._in_flight >= self._max_in_flight:
            self.sync()

    def sync(self):
        """Collect the replies to the commands sent; raise if the server refused one."""
        while self._in_flight:
            reply = self.zmq_socket.recv_multipart()[-1]
            self._in_flight -= 1
            if reply != b"ok":
                raise MeshcatServerError(f"the meshcat server at {self.zmq_url} refused a command: {reply!r}")

    def _request(self, *frames):
        self.sync()
        self.zmq_socket.send_multipart([b"", *frames])
        return self.zmq_socket.recv_multipart()[-1]

    def request_web_url(self):
        return self._request(b"url").decode("utf-8")

    def get_scene(self):
        return self._request(b"get_scene").decode("utf-8")

    def wait(self):
        return self._request(b"wait").decode("utf-8")

    def get_image(self):
        from PIL import Image

        data = CaptureImage().lower()
        return Image.open(io.BytesIO(self._request(data["type"].encode("utf-8"), b"", umsgpack.packb(data))))

    def close(self):
        if self.zmq_socket is not None:
            self.zmq_socket.close(linger=0)
            self.zmq_socket = None
        self._in_flight = 0


class _SetAnimation:
    """A ``set_animation`` command with its key frames as typed arrays.

    meshcat's own Animation sends every key as a ``{time, value}`` map, which takes
    seconds to pack for a study's runs; three.js also reads a track given as flat
    ``times`` and ``values`` arrays (its own JSON form), which the viewer's
    msgpack decoder turns into Float32Arrays directly.
    """

    def __init__(self, animations, play, repetitions):
        self.animations, self.play, self.repetitions = animations, bool(play), int(repetitions)

    def lower(self):
        return {"type": "set_animation", "path": "", "animations": self.animations,
                "options": {"play": self.play, "repetitions": self.repetitions}}


def _float32(values):
    return umsgpack.Ext(0x17, np.ascontiguousarray(values, dtype=np.float32).tobytes())


class MeshcatScene:
    """A Meshcat viewer showing robot runs; owns its server unless given one.

    Parameters
    ----------
    server : MeshcatServer, optional
        A running server to draw into (not stopped by :meth:`close`).
    zmq_url : str, optional
        Address of a server started elsewhere (``meshcat-server``, another
        process), e.g. ``"tcp://127.0.0.1:6000"``; not stopped by :meth:`close`.
        With neither ``server`` nor ``zmq_url``, the scene starts its own server and
        stops it on :meth:`close`.
    host : str
        Address its own server's web page listens on (see :class:`MeshcatServer`):
        this machine only by default.
    camera : CameraView
    style : SceneStyle
    timeout : float
        Seconds to wait for the server to answer a command.
    clear : bool
        Delete what an earlier session left under ``/meshcat/pdsc`` of a reused server.

    Notes
    -----
    Commands go to the server without waiting for each reply. Most methods return
    once the server has confirmed everything; :meth:`extend_trace` and
    :meth:`finish_run`, called during runs, return at once and their replies are
    collected by the next call, so the server works in parallel with the
    simulation (a dead server is then reported by that next call).

    Examples
    --------
    >>> with MeshcatScene() as scene:                       # doctest: +SKIP
    ...     observer = MeshcatTrace(scene)
    ...     simulate(..., observer=observer)
    ...     scene.save_html("run.html")
    ...     serve_until_interrupt(scene)
    """

    def __init__(self, server=None, *, zmq_url=None, camera=CameraView(), style=SceneStyle(), timeout=10.0,
                 clear=True, host="127.0.0.1"):
        if server is not None and zmq_url is not None:
            raise PdscError("give a MeshcatScene either a server or a zmq_url, not both")
        self.camera = camera
        self.style = style
        self.timeout = float(timeout)
        self._owns_server = server is None and zmq_url is None
        if self._owns_server:
            server = MeshcatServer(host=host).start()
        elif server is not None and not server.running:
            raise MeshcatServerError(f"{server!r} is not running; call its start() first")
        self.server = server
        self.zmq_url = server.zmq_url if server is not None else str(zmq_url)
        try:
            self._window = _Window(self.zmq_url, 1000 * self.timeout)
        except zmq.ZMQError:
            self._stop_owned_server()
            raise MeshcatServerError(
                f"no meshcat server answers at {self.zmq_url} within {self.timeout:g} s; start one "
                "(`meshcat-server`) or let pdsc start its own (no zmq_url)") from None
        self.vis = meshcat.Visualizer(window=self._window)
        self.web_url = self._window.web_url
        self.runs: dict[str, RunTrace] = {}
        self._replay_loaded = True
        self._hidden_groups: set[str] = set()
        self._colors: dict[str, int] = {}
        self._frame_points = np.zeros((0, 3))
        self.frame: CameraFrame | None = None
        try:
            self._setup(clear)
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ set-up
    @_talks_to_server
    def _setup(self, clear):
        if clear:
            self.vis[ROOT].delete()
        bg = list(color_rgb(parse_color(self.style.background)))
        self.vis["/Background"].set_property("top_color", bg)
        self.vis["/Background"].set_property("bottom_color", bg)
        self.vis["/Grid"].set_property("visible", bool(self.style.show_grid))
        self.vis["/Axes"].set_property("visible", bool(self.style.show_axes))
        self.set_camera()

    @property
    def url(self) -> str:
        """The viewer's web address (open it in a browser)."""
        return self.web_url

    def color_of(self, label) -> str:
        """``"#rrggbb"`` of a label's trace (assigned on first use)."""
        if label not in self._colors:
            if label in self.style.colors:
                c = parse_color(self.style.colors[label], f"colour of {label!r}")
            elif label in COLORS:
                c = parse_color(COLORS[label])
            else:
                used = len([lab for lab in self._colors if lab not in self.style.colors and lab not in COLORS])
                c = parse_color(self.style.palette[used % len(self.style.palette)])
            self._colors[label] = c
        return color_hex(self._colors[label])

    def legend(self) -> dict[str, str]:
        """Label -> trace colour of every run in the scene."""
        return {run.label: run.color for run in self.runs.values()}

    # ------------------------------------------------------------------ camera
    @_talks_to_server
    def set_camera(self, camera: CameraView | None = None) -> CameraFrame:
        """Place the camera (default: the scene's :class:`CameraView`) to frame every run."""
        if camera is not None:
            self.camera = camera
        frame = self.camera.fit(self._frame_points if len(self._frame_points) else np.zeros((1, 3)))
        node = self.vis["/Cameras/default/rotated/<object>"]
        self.vis["/Cameras/default"].set_transform(np.eye(4))
        far = 2.0 * frame.distance + 10.0
        if frame.projection == "orthographic":
            node.set_object(mg.OrthographicCamera(frame.left, frame.right, frame.top, frame.bottom, 0.01, far))
        else:
            node.set_object(mg.PerspectiveCamera(fov=frame.fov, aspect=frame.aspect, near=0.01, far=far))
        node.set_property("position", frame.local_position())
        self.frame = frame
        self._draw_legend()
        return frame

    def _draw_legend(self):
        if not self.style.legend or not self.runs:
            return
        from pdsc.viz.legend import legend_object, legend_png
        png, w, h = legend_png(self.legend(), self.style.desired_color, self.style.magnify)
        # Half way to the camera: in front of every arm and trace (the camera backs off 2 reach + 2 m).
        depth = 0.5 * self.frame.distance
        geometry, material, pose = legend_object(png, w, h, self.frame, depth)
        self.vis[f"{ROOT}/legend"].set_object(geometry, material)
        self.vis[f"{ROOT}/legend"].set_transform(pose)

    def _include_in_frame(self, points, arm=False):
        """Add points the camera must show; refit it when one falls outside the picture.

        The arm's points (``arm=True``) are left out when the camera frames the contour only.
        """
        if arm and self.camera.fit_to == "contour":
            return
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        points = points[np.all(np.isfinite(points), axis=1)]
        self._frame_points = np.vstack([self._frame_points, points])
        if self.camera.bounds is not None or len(points) == 0:
            return
        f = self.frame
        a, b = points @ np.asarray(f.right_axis), points @ np.asarray(f.up_axis)
        if not np.all((a >= f.left) & (a <= f.right) & (b >= f.bottom) & (b <= f.top)):
            self.set_camera()

    # ------------------------------------------------------------------ runs
    @_talks_to_server
    def add_run(self, robot, desired_path_world, label, group=None) -> RunTrace:
        """Start drawing a run: its desired contour, and its arm (no trace yet).

        A run with the same label and group replaces the earlier one.

        Parameters
        ----------
        robot : pdsc.model.robot.Robot
        desired_path_world : (N, 3) array
            Desired end-effector positions, world frame.
        label : str
            Name of the run (the controller's); it gives the trace its colour. It is a
            node of the scene tree, so it cannot contain '/'.
        group : str, optional
            What the run belongs to (the contour); runs of other groups are hidden.

        Returns
        -------
        RunTrace
            Its ``key`` names the run in :meth:`extend_trace` and :meth:`finish_run`.
        """
        label = _check_name(label, "run label")
        group = None if group is None else _check_name(group, "run group")
        desired = np.asarray(desired_path_world, dtype=float)
        if desired.ndim != 2 or desired.shape[1] != 3 or len(desired) < 2:
            raise PdscError(f"desired path of run {label!r} must be an (N, 3) array with N >= 2, "
                            f"got shape {desired.shape}")
        if not np.all(np.isfinite(desired)):
            bad = int(np.argmax(~np.all(np.isfinite(desired), axis=1)))
            raise PdscError(f"desired path of run {label!r} has a non-finite point at row {bad}: {desired[bad]}")
        new_label = label not in self.legend()
        run = RunTrace(label, group, self.color_of(label), robot, desired, np.zeros((0, 3)))
        if run.key in self.runs:
            self.vis[run.path].delete()
            del self.runs[run.key]
        for other in self.runs.values():
            self.vis[f"{other.path}/robot"].set_property("visible", False)
        groups = {r.group for r in self.runs.values() if r.group is not None}
        for g in sorted(groups - {group} - self._hidden_groups):
            self.vis[f"{ROOT}/runs/{g}"].set_property("visible", False)
            self._hidden_groups.add(g)
        if group in self._hidden_groups:
            self.vis[f"{ROOT}/runs/{group}"].set_property("visible", True)
            self._hidden_groups.discard(group)
        run._data = robot.model.createData()
        if robot.visual_model is not None and robot.visual_model.ngeoms > 0:
            viz = MeshcatVisualizer(robot.model, None, robot.visual_model, data=run._data)
            viz.initViewer(viewer=self.vis)
            viz.loadViewerModel(rootNodeName=f"{run.path}/robot")
            run._visualizer = viz
            run._visual_data = viz.visual_data
        self.runs[run.key] = run
        # Until the first samples come, the arm stands in its neutral configuration
        # (not with every link piled up at the origin).
        pin.framesForwardKinematics(robot.model, run._data, robot.q0)
        self._show_pose(run)
        self.vis[f"{run.path}/desired"].set_object(mg.Line(
            mg.PointsGeometry(desired.T.astype(np.float32)),
            mg.LineBasicMaterial(color=parse_color(self.style.desired_color))))
        base = robot.model.jointPlacements[1].translation
        self._include_in_frame(desired)
        self._include_in_frame(base, arm=True)
        if new_label:
            self._draw_legend()
        return run

    @_talks_to_server(wait=False)
    def extend_trace(self, key, theta) -> None:
        """Draw the trace of newly logged samples and move the arm to the last one.

        Parameters
        ----------
        key : str
            The run's :attr:`RunTrace.key` (its label when it has no group).
        theta : (k, nv) array
            Joint angles of consecutive log samples; rows with a non-finite entry are
            skipped.
        """
        run = self._run(key)
        theta = _angles(run, theta)
        first = run._seen
        run._seen += len(theta)
        theta = theta[np.all(np.isfinite(theta), axis=1)]
        if len(theta) == 0:
            return
        index = first + np.arange(len(theta))
        keep = index % int(self.style.trace_stride) == 0
        keep[-1] = True
        new = self._ee_positions(run, theta[keep])
        self._show_pose(run)
        # The piece starts at the previous piece's end, so that pieces join.
        piece = self._magnified(run, np.vstack([run.points[-1:], new]))
        if self._draw_piece(run, f"live{run.pieces:05d}", piece):
            run.pieces += 1
        run.points = np.vstack([run.points, new])
        if self.style.magnify != 1.0:
            self._include_in_frame(piece)
        if first == 0:
            self._include_in_frame(self._robot_extent(run), arm=True)

    @_talks_to_server(wait=False)
    def finish_run(self, key, t, theta) -> None:
        """Redraw a run from its complete log and prepare its replay animation.

        The camera is refitted if the arm left the picture during the run.

        Parameters
        ----------
        key : str
            The run's :attr:`RunTrace.key`.
        t : (K,) array
            Log times (s).
        theta : (K, nv) array
            Joint angles; samples with a non-finite time or angle (a diverged run) are
            left out.
        """
        run = self._run(key)
        theta = _angles(run, theta)
        t = np.asarray(t, dtype=float).reshape(-1)
        if len(t) != len(theta):
            raise PdscError(f"run {key!r}: {len(t)} log times but {len(theta)} rows of joint angles")
        ok = np.isfinite(t) & np.all(np.isfinite(theta), axis=1)
        t, theta = t[ok], theta[ok]
        self.vis[f"{run.path}/trace"].delete()
        run.pieces, run.points, run._tracks = 0, np.zeros((0, 3)), {}
        run.finished = True
        self._replay_loaded = False
        if len(t) == 0:
            return
        fps, speed = int(self.style.replay_fps), float(self.style.replay_speed)
        n_frames = int(np.ceil((t[-1] - t[0]) * fps / speed)) + 1
        keep = np.arange(len(t)) % int(self.style.trace_stride) == 0
        keep[-1] = True
        tk = t[keep]
        points = self._ee_positions(run, theta[keep])
        drawn = self._magnified(run, points)
        # Equal slices of time, each drawn when the replay reaches its end.
        n_seg = max(1, min(n_frames - 1, int(self.style.max_replay_segments)))
        edges = np.linspace(t[0], t[-1], n_seg + 1)
        seg = np.clip(np.searchsorted(edges, tk, side="right") - 1, 0, n_seg - 1)
        for s in range(n_seg):
            idx = np.flatnonzero(seg == s)
            if len(idx) == 0:
                continue
            piece = drawn[max(idx[0] - 1, 0):idx[-1] + 1]
            name = f"{run.pieces:04d}"
            if self._draw_piece(run, name, piece):
                run.pieces += 1
                frame = min(n_frames - 1, int(np.ceil((edges[s + 1] - t[0]) * fps / speed - 1e-9)))
                times, values = ([0], [True]) if frame == 0 else ([0, frame], [False, True])
                run._tracks[f"{run.path}/trace/{name}"] = [
                    {"name": ".visible", "type": "boolean", "times": times, "values": values}]
        run.points = points
        if run._visualizer is not None:
            times = np.minimum(t[0] + np.arange(n_frames) * speed / fps, t[-1])
            frames = np.column_stack([np.interp(times, t, theta[:, j]) for j in range(theta.shape[1])])
            model, vmodel = run.robot.model, run.robot.visual_model
            n_geom = vmodel.ngeoms
            position = np.empty((n_geom, n_frames, 3))
            quaternion = np.empty((n_geom, n_frames, 4))
            for k, th in enumerate(frames):
                pin.forwardKinematics(model, run._data, run.robot.configuration(th))
                pin.updateGeometryPlacements(model, run._data, vmodel, run._visual_data)
                for i, placement in enumerate(run._visual_data.oMg):
                    position[i, k] = placement.translation
                    quaternion[i, k] = pin.Quaternion(placement.rotation).coeffs()   # x, y, z, w as three.js
            key_times = _float32(np.arange(n_frames))
            for i, g in enumerate(vmodel.geometryObjects):
                name = run._visualizer.getViewerNodeName(g, pin.GeometryType.VISUAL)
                run._tracks[name] = [
                    {"name": ".position", "type": "vector3", "times": key_times, "values": _float32(position[i])},
                    {"name": ".quaternion", "type": "quaternion", "times": key_times,
                     "values": _float32(quaternion[i])}]
        # Frame the whole motion (the arm at a score of instants), not only its start.
        extent = []
        for th in theta[np.linspace(0, len(theta) - 1, min(len(theta), 20)).astype(int)]:
            self._ee_positions(run, th[None, :])
            extent.append(self._robot_extent(run))
        self._include_in_frame(drawn)
        self._include_in_frame(np.vstack(extent), arm=True)
        self._ee_positions(run, theta[-1:])
        self._show_pose(run)

    def _run(self, key) -> RunTrace:
        if key not in self.runs:
            raise PdscError(f"no run {key!r} in the scene (runs: {', '.join(self.runs) or 'none'}); "
                            "start it with add_run")
        return self.runs[key]

    def _magnified(self, run, points):
        return magnify(points, run.desired, self.style.magnify)

    def _ee_positions(self, run, theta):
        """End-effector positions of rows of angles; leaves run._data at the last row."""
        robot = run.robot
        out = np.empty((len(theta), 3))
        for i, th in enumerate(theta):
            pin.framesForwardKinematics(robot.model, run._data, robot.configuration(th))
            out[i] = run._data.oMf[robot.ee_frame_id].translation
        return out

    def _robot_extent(self, run):
        """Points the picture must contain to show the arm at its current pose.

        The corners of each visual's bounding box where Coal provides one (meshes are
        far bigger than the joint origins), the joint origins otherwise.
        """
        model = run.robot.model
        points = [run._data.oMi[j].translation for j in range(1, model.njoints)]
        points.append(run._data.oMf[run.robot.ee_frame_id].translation)
        if run._visualizer is not None:
            vmodel = run.robot.visual_model
            pin.updateGeometryPlacements(model, run._data, vmodel, run._visual_data)
            for g, placement in zip(vmodel.geometryObjects, run._visual_data.oMg):
                try:
                    g.geometry.computeLocalAABB()
                    lo, hi = g.geometry.aabb_local.min_, g.geometry.aabb_local.max_
                except AttributeError:
                    continue
                corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                                    for z in (lo[2], hi[2])]) * np.asarray(g.meshScale)
                points.extend(corners @ placement.rotation.T + placement.translation)
        return np.array(points)

    def _show_pose(self, run):
        if run._visualizer is not None:
            run._visualizer.display()

    def _draw_piece(self, run, name, points) -> bool:
        vertices, faces = tube_mesh(points, self.style.trace_radius, int(self.style.tube_sides),
                                    self.frame.back_axis if self.frame is not None else (0.0, -1.0, 0.0))
        if vertices is None:
            return False
        # Unlit, so that the trace shows its exact colour from every side.
        self.vis[f"{run.path}/trace/{name}"].set_object(
            mg.TriangularMeshGeometry(vertices, faces), mg.MeshBasicMaterial(color=self._colors[run.label]))
        return True

    # ------------------------------------------------------------------ replay
    @_talks_to_server
    def replay(self, play=True, repetitions=1) -> None:
        """Load the animation of all finished runs into the viewer, and play it.

        The arms move as logged and each trace grows behind its end effector, at
        ``style.replay_speed`` simulated seconds per second; the viewer's
        "Animations" panel has play/pause and a time slider. With ``play=False``
        the animation is loaded and waits there.
        """
        animations = [{"path": self.vis[name].path.lower(),
                       "clip": {"fps": int(self.style.replay_fps), "name": "default", "tracks": tracks}}
                      for run in self.runs.values() if run.finished for name, tracks in run._tracks.items()]
        if animations:
            self._window.send(_SetAnimation(animations, play, repetitions))
        self._replay_loaded = True

    # ------------------------------------------------------------------ export
    @_talks_to_server
    def static_html(self) -> str:
        """A self-contained HTML page of the scene as it is now (viewer code included).

        It holds the replay animation of the finished runs, not playing (the
        "Animations" panel starts it).
        """
        if not self._replay_loaded:
            self.replay(play=False)
        return self.vis.static_html()

    def save_html(self, path) -> Path:
        """Write :meth:`static_html` to a file; returns its path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        return write_text(path, self.static_html())

    def jupyter_cell(self, height=400):
        """A notebook cell showing the live viewer (an iframe on :attr:`url`).

        The browser running the notebook must reach the server's address; for a
        remote kernel use :meth:`static_cell`.
        """
        return self.vis.jupyter_cell(height=height)

    @_talks_to_server
    def static_cell(self, height=400):
        """A notebook cell embedding the scene as it is now (works with remote kernels)."""
        if not self._replay_loaded:
            self.replay(play=False)
        return self.vis.render_static(height=height)

    # ------------------------------------------------------------------ life cycle
    def close(self) -> None:
        """Disconnect (once the server has every command), and stop the server if this scene started it."""
        if self.server is None or self.server.running:
            with contextlib.suppress(zmq.ZMQError, MeshcatServerError):
                self._window.sync()
        self._window.close()
        self._stop_owned_server()

    def _stop_owned_server(self):
        if self._owns_server and self.server is not None:
            self.server.stop()

    def __enter__(self) -> MeshcatScene:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self):
        return f"MeshcatScene({self.web_url}, runs: {', '.join(self.runs) or 'none'})"


def _check_name(name, what) -> str:
    if not isinstance(name, str) or not name.strip():
        raise PdscError(f"{what} {name!r} must be a non-empty string")
    if "/" in name:
        raise PdscError(f"{what} {name!r} contains '/', which Meshcat reads as a path separator")
    return name


def _angles(run, theta):
    theta = np.asarray(theta, dtype=float)
    if theta.ndim == 1 and run.robot.nv == 1:
        theta = theta[:, None]
    if theta.ndim != 2 or theta.shape[1] != run.robot.nv:
        raise PdscError(f"run {run.key!r}: joint angles must be a (k, {run.robot.nv}) array for "
                        f"{run.robot.name}, got shape {theta.shape}")
    return theta
