"""Test helpers: a real headless Chromium driven over the DevTools protocol, and a
check that tests leave no processes behind.

Chromium is Debian's ``chromium`` (``scripts/install-system-deps`` installs it).
:func:`require_chromium` skips a test where it is missing, except under
``CI=true``, where a missing browser fails the test. The DevTools websocket is
spoken with tornado's client (a dependency of meshcat), so no other package is
needed.
"""

from __future__ import annotations

import asyncio
import base64
import io
import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")

#: Software WebGL (SwiftShader) and no background traffic: the same pixels on any machine.
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-dev-shm-usage",
    "--hide-scrollbars",
    "--mute-audio",
)

#: Environment variable whose value marks the processes started during one test.
TAG_VARIABLE = "PDSC_TEST_PROCESS_TAG"


def in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


def require_chromium(path=CHROMIUM) -> Path:
    """The Chromium executable, or skip the test (fail it under ``CI=true``)."""
    path = Path(path)
    if path.is_file() and os.access(path, os.X_OK):
        return path
    reason = f"headless Chromium not found at {path} (install it with scripts/install-system-deps)"
    if in_ci():
        pytest.fail(f"CI=true but {reason}")
    pytest.skip(reason)


def tagged_processes(tag) -> list[tuple[int, str]]:
    """(pid, command line) of live processes whose environment has ``TAG_VARIABLE=tag``."""
    needle = f"{TAG_VARIABLE}={tag}".encode()
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            environ = (entry / "environ").read_bytes()
            status = (entry / "status").read_text()
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
        except OSError:
            continue
        if "\nState:\tZ" in status:
            continue
        if needle in environ.split(b"\0"):
            found.append((int(entry.name), cmdline))
    return found


def processes_left(tag, grace=5.0) -> list[tuple[int, str]]:
    """:func:`tagged_processes` that are still alive after ``grace`` seconds.

    A process on its way out (a server noticing its parent is gone, a browser's helper
    processes after their leader) is not left behind; checking at the very instant a
    test ends made the leftover checks fail now and then on a loaded machine.
    """
    deadline = time.monotonic() + grace
    while True:
        left = tagged_processes(tag)
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.05)


class Chromium:
    """A headless Chromium with one page, driven over the DevTools protocol.

    Parameters
    ----------
    width, height : int
        Viewport size in CSS pixels (device scale factor 1).
    timeout : float
        Seconds to wait for the browser to start and for each reply.
    executable : Path
    env : dict, optional
        Environment of the browser process.
    """

    def __init__(self, width=800, height=600, timeout=30.0, executable=CHROMIUM, env=None):
        self.width, self.height, self.timeout = int(width), int(height), float(timeout)
        self.executable = Path(executable)
        self.env = env
        self._proc = None
        self._profile = None
        self._loop = None
        self._ws = None
        self._session = None
        self._next_id = 0

    # ------------------------------------------------------------------ life cycle
    def start(self) -> Chromium:
        try:
            return self._start()
        except BaseException:
            self.close()
            raise

    def _start(self) -> Chromium:
        self._profile = Path(tempfile.mkdtemp(prefix="pdsc-chromium-"))
        log = open(self._profile / "chromium.log", "w")
        args = [str(self.executable), *CHROMIUM_FLAGS, f"--user-data-dir={self._profile / 'profile'}",
                f"--window-size={self.width},{self.height}", "--remote-debugging-port=0", "about:blank"]
        self._proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                      start_new_session=True, env=self.env)
        log.close()
        port_file = self._profile / "profile" / "DevToolsActivePort"
        deadline = time.monotonic() + self.timeout
        while not (port_file.is_file() and len(port_file.read_text().split()) >= 2):
            if self._proc.poll() is not None or time.monotonic() > deadline:
                output = (self._profile / "chromium.log").read_text(errors="replace")[-3000:]
                raise RuntimeError(f"Chromium did not open its DevTools port; its output:\n{output}")
            time.sleep(0.05)
        port, path = port_file.read_text().split()[:2]
        from tornado.websocket import websocket_connect

        self._loop = asyncio.new_event_loop()
        url = f"ws://127.0.0.1:{port}{path}"

        async def connect():
            return await websocket_connect(url, max_message_size=256 * 2**20)

        self._ws = self._run(connect())
        target = self._send("Target.createTarget", {"url": "about:blank"}, session=False)["targetId"]
        self._session = self._send("Target.attachToTarget", {"targetId": target, "flatten": True},
                                   session=False)["sessionId"]
        self._send("Emulation.setDeviceMetricsOverride",
                   {"width": self.width, "height": self.height, "deviceScaleFactor": 1, "mobile": False})
        self._send("Page.enable")
        return self

    def close(self) -> None:
        if self._ws is not None:
            self._ws.close()
            self._ws = None
        if self._loop is not None:
            self._loop.close()
            self._loop = None
        if self._proc is not None:
            for sig in (signal.SIGTERM, signal.SIGKILL):
                try:
                    os.killpg(self._proc.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    self._proc.wait(timeout=10)
                    break
                except subprocess.TimeoutExpired:
                    continue
            self._proc.wait()
            self._proc = None
        if self._profile is not None:
            shutil.rmtree(self._profile, ignore_errors=True)
            self._profile = None

    def __enter__(self) -> Chromium:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ protocol
    def _run(self, coroutine):
        # Tornado creates its futures on the running loop, so everything runs inside ours.
        return self._loop.run_until_complete(asyncio.wait_for(coroutine, self.timeout))

    async def _write(self, text):
        await self._ws.write_message(text)

    async def _read(self):
        return await self._ws.read_message()

    def _send(self, method, params=None, session=True):
        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = self._session
        self._run(self._write(json.dumps(message)))
        while True:
            raw = self._run(self._read())
            if raw is None:
                raise RuntimeError(f"Chromium closed the DevTools connection during {method}")
            reply = json.loads(raw)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise RuntimeError(f"DevTools {method} failed: {reply['error']}")
                return reply.get("result", {})

    # ------------------------------------------------------------------ page
    def navigate(self, url) -> None:
        """Load ``url`` and wait for the document to finish loading."""
        self._send("Page.navigate", {"url": str(url)})
        self.wait_for("document.readyState === 'complete'")

    def evaluate(self, expression, await_promise=False):
        """Value of a JavaScript expression in the page (JSON-serialisable)."""
        result = self._send("Runtime.evaluate", {"expression": expression, "returnByValue": True,
                                                 "awaitPromise": await_promise})
        if "exceptionDetails" in result:
            raise RuntimeError(f"JavaScript error in {expression!r}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def wait_for(self, expression, timeout=None):
        """Poll a JavaScript expression until it is truthy; returns its value."""
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        while True:
            try:
                value = self.evaluate(expression)
            except RuntimeError:
                value = None
            if value:
                return value
            if time.monotonic() > deadline:
                raise TimeoutError(f"page condition not met within the time-out: {expression}")
            time.sleep(0.05)

    def next_frames(self, n=3) -> None:
        """Wait until the page has rendered ``n`` more animation frames."""
        self.evaluate("new Promise(done => { let k = %d; const step = () => (--k > 0) ? "
                      "requestAnimationFrame(step) : done(true); requestAnimationFrame(step); })" % n,
                      await_promise=True)

    def screenshot(self, path=None) -> np.ndarray:
        """The viewport as an (height, width, 3) uint8 RGB array (also saved to ``path``)."""
        from PIL import Image

        data = base64.b64decode(self._send("Page.captureScreenshot", {"format": "png"})["data"])
        if path is not None:
            Path(path).write_bytes(data)
        return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
