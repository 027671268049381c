"""The Meshcat server process: started, reused and stopped explicitly.

meshcat 0.3.2 leaves the server's life to chance: ``Visualizer()`` starts one as a
child that is only killed at interpreter exit, ``Visualizer.close()`` fails
(``ViewerWindow`` has no ``close``), and a server left running by an earlier
session silently pushes the next one to the following free ports, so the URL
printed last time no longer works. :class:`MeshcatServer` owns the process: it
starts it in its own process group, reads the two URLs it announces, reports
ports that were already taken, and terminates the whole group on
:meth:`MeshcatServer.stop` (or at exit, or when the parent process dies).
"""

from __future__ import annotations

import atexit
import ipaddress
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

from pdsc.errors import PdscError

__all__ = ["MeshcatServerError", "MeshcatServer", "network_exposure"]

#: Runs meshcat's own ZMQ/websocket bridge. Its ``main()`` cannot fix the web port,
#: hence the direct use of ``ZMQWebSocketBridge``; the periodic check makes the
#: server exit when the process that started it is gone (killed with SIGKILL, say),
#: which atexit handlers cannot cover.
_SERVER_CODE = """
import os, sys
import tornado.ioloop
from meshcat.servers.zmqserver import ZMQWebSocketBridge
zmq_url, port, parent, log, web_host = (sys.argv[1] or None, int(sys.argv[2]) if sys.argv[2] else None,
                                        int(sys.argv[3]), sys.argv[4], sys.argv[5])

class Bridge(ZMQWebSocketBridge):
    # meshcat's app.listen(port) binds every interface; bind the web server to web_host.
    # The ZMQ socket takes scene commands: it stays on loopback (meshcat's host).
    def make_app(self):
        app = super().make_app()
        listen = app.listen
        app.listen = lambda port, **kw: listen(port, address=web_host, **kw)
        return app

bridge = Bridge(zmq_url=zmq_url, port=port)
print("zmq_url=" + bridge.zmq_url, flush=True)
url_host = web_host if web_host not in ("", "0.0.0.0", "::") else "127.0.0.1"
# The URL the bridge hands to clients (Visualizer.url()) too, not only the one printed here.
bridge.web_url = bridge.web_url.replace("//127.0.0.1:", "//" + (f"[{url_host}]" if ":" in url_host else url_host) + ":", 1)
print("web_url=" + bridge.web_url, flush=True)
if parent:
    def check_parent():
        if os.getppid() != parent:
            # Nobody is left to clean up after this server but itself.
            try:
                os.unlink(log)
            except OSError:
                pass
            bridge.ioloop.stop()
    tornado.ioloop.PeriodicCallback(check_parent, 500).start()
try:
    bridge.run()
except KeyboardInterrupt:
    pass
"""

_PORT_IN_USE = re.compile(r"^Port: (\d+) in use", re.MULTILINE)


class MeshcatServerError(PdscError):
    """A Meshcat server that cannot be started, or does not answer."""


class MeshcatServer:
    """A ``meshcat`` ZMQ/websocket server in a subprocess that this object owns.

    Parameters
    ----------
    zmq_url : str, optional
        Address to bind the ZMQ socket to, e.g. ``"tcp://127.0.0.1:6000"``. Default:
        meshcat's choice, the first free port from 6000 up. An explicit address that
        is taken is an error rather than a silent move to another one.
    web_port : int, optional
        Port of the HTTP/websocket server; default the first free one from 7000 up.
    host : str
        Address the HTTP/websocket server listens on: ``"127.0.0.1"`` (default), this
        machine only. Its websocket takes scene commands from whoever connects, so
        another address (``"0.0.0.0"`` for every interface) shares the viewer with
        the network and :meth:`start` warns. The ZMQ socket stays on loopback.
    start_timeout : float
        Seconds to wait for the server to announce its URLs.
    exit_with_parent : bool
        Make the server exit by itself when the process that started it dies.

    Notes
    -----
    Use it as a context manager, or call :meth:`start` and :meth:`stop`. The
    server's output goes to a log file (:attr:`log_path`) rather than a pipe: it
    prints a line for every browser connection, and an unread pipe would fill up
    and block the server.
    """

    def __init__(self, zmq_url=None, web_port=None, *, host="127.0.0.1", start_timeout=20.0,
                 exit_with_parent=True):
        if not isinstance(host, str):
            raise MeshcatServerError(f"meshcat server host must be an address (a string), got {host!r}")
        self.host = host
        self.requested_zmq_url = zmq_url
        self.requested_web_port = None if web_port is None else int(web_port)
        self.start_timeout = float(start_timeout)
        self.exit_with_parent = bool(exit_with_parent)
        self.zmq_url: str | None = None
        self.web_url: str | None = None
        self.displaced_ports: tuple[int, ...] = ()
        self.log_path: Path | None = None
        self._proc: subprocess.Popen | None = None

    # ------------------------------------------------------------------ life cycle
    def start(self) -> MeshcatServer:
        """Start the server and wait until it has announced its URLs.

        Returns
        -------
        MeshcatServer
            ``self``, so that ``MeshcatServer().start()`` reads naturally.

        Raises
        ------
        MeshcatServerError
            If the process exits before announcing its URLs (e.g. the requested ZMQ
            address is in use) or does not announce them within ``start_timeout``.
        """
        if self.running:
            return self
        _check_host(self.host)
        fd, log_name = tempfile.mkstemp(prefix="pdsc-meshcat-", suffix=".log")
        self.log_path = Path(log_name)
        args = [sys.executable, "-u", "-c", _SERVER_CODE, self.requested_zmq_url or "",
                "" if self.requested_web_port is None else str(self.requested_web_port),
                str(os.getpid()) if self.exit_with_parent else "0", str(self.log_path), self.host]
        # Own session: a Ctrl-C in the terminal or a notebook interrupt must not kill the
        # server behind the user's back, and stop() can signal exactly its process group.
        with os.fdopen(fd, "w") as log:
            self._proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                          start_new_session=True)
        atexit.register(self.stop)
        deadline = time.monotonic() + self.start_timeout
        while True:
            text = self.log_path.read_text(errors="replace")
            zmq_url = re.search(r"^zmq_url=(\S+)$", text, re.MULTILINE)
            web_url = re.search(r"^web_url=(\S+)$", text, re.MULTILINE)
            if zmq_url and web_url:
                break
            if self._proc.poll() is not None:
                code = self._proc.returncode
                self.stop()
                raise MeshcatServerError(
                    f"the meshcat server exited with code {code} before it was ready "
                    f"(zmq_url={self.requested_zmq_url}, web_port={self.requested_web_port}); "
                    f"its output:\n{_tail(text)}")
            if time.monotonic() > deadline:
                self.stop()
                raise MeshcatServerError(
                    f"the meshcat server did not announce its URLs within {self.start_timeout:g} s; "
                    f"its output:\n{_tail(text)}")
            time.sleep(0.02)
        self.zmq_url, self.web_url = zmq_url.group(1), web_url.group(1)
        exposure = network_exposure(self.host)
        if exposure:
            warnings.warn(f"the Meshcat viewer {self.web_url} listens on {exposure}: anyone who can reach it can "
                          "see the scene and send it commands", RuntimeWarning, stacklevel=2)
        self.displaced_ports = tuple(int(p) for p in _PORT_IN_USE.findall(text))
        if self.displaced_ports:
            warnings.warn(
                f"ports {', '.join(map(str, self.displaced_ports))} were in use (another meshcat server, "
                f"perhaps left over from an earlier session?); this one serves {self.web_url} "
                f"and listens on {self.zmq_url}", RuntimeWarning, stacklevel=2)
        return self

    def stop(self, timeout=5.0) -> None:
        """Terminate the server's process group (SIGTERM, then SIGKILL after ``timeout`` s)."""
        atexit.unregister(self.stop)
        proc, self._proc = self._proc, None
        if proc is not None:
            for sig in (signal.SIGTERM, signal.SIGKILL):
                try:
                    os.killpg(proc.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    proc.wait(timeout=timeout)
                    break
                except subprocess.TimeoutExpired:
                    continue
            # The group can outlive its leader only if the server forked, which it does
            # not; reap the leader in every case so that no zombie is left.
            proc.wait()
        if self.log_path is not None:
            self.log_path.unlink(missing_ok=True)
            self.log_path = None

    @property
    def running(self) -> bool:
        """Whether the server process is alive."""
        return self._proc is not None and self._proc.poll() is None

    @property
    def pid(self) -> int | None:
        """Process id of the server (also its process group id), or None when stopped."""
        return None if self._proc is None else self._proc.pid

    def __enter__(self) -> MeshcatServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def __repr__(self):
        state = f"running, pid {self.pid}, {self.web_url}" if self.running else "stopped"
        return f"MeshcatServer({state})"


def network_exposure(host) -> str | None:
    """Where beyond this machine a server listening on ``host`` is reachable: None for loopback.

    ``"every network interface"`` for ``""``, ``0.0.0.0`` and ``::``; the address itself
    for any other that is not a loopback address (127.0.0.0/8, ::1, ``localhost``).
    """
    if host in ("", "0.0.0.0", "::"):
        return "every network interface"
    try:
        infos = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except socket.gaierror:
        return host
    return None if all(ipaddress.ip_address(info[4][0]).is_loopback for info in infos) else host


def _check_host(host):
    """Refuse, before the server starts, a host this machine cannot listen on.

    meshcat would take the failure for a port in use and try the next thousand ports.
    """
    try:
        family, kind, _, _, address = socket.getaddrinfo(host or None, 0, type=socket.SOCK_STREAM,
                                                         flags=socket.AI_PASSIVE)[0]
    except socket.gaierror as exc:
        raise MeshcatServerError(f"meshcat server host {host!r}: not an address ({exc.strerror})") from None
    try:
        with socket.socket(family, kind) as probe:
            probe.bind(address)
    except OSError as exc:
        raise MeshcatServerError(f"meshcat server host {host!r}: cannot listen there ({exc.strerror})") from None


def _tail(text, lines=20):
    return "\n".join(text.strip().splitlines()[-lines:]) or "(nothing)"
