"""Headless Chromium over the DevTools protocol (--remote-debugging-pipe), standard library only.

`inspect_page(html_path, screenshot_path)` loads a local file unmodified, waits for it to
load, and returns what a reader would see: every <figure class="plot">'s rendered size, the
console messages and log entries of level error or warning, uncaught exceptions, and every
request that was not the page itself; given a path, it also saves a full-page PNG screenshot.
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "chrome")


def find_chromium() -> str | None:
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


class Pipe:
    """CDP over fds 3 (to the browser) and 4 (from it); messages are JSON ending in NUL."""

    def __init__(self, binary: str, user_data_dir: str):
        to_browser_r, self._w = os.pipe()
        self._r, from_browser_w = os.pipe()

        # the child reads commands on fd 3 and writes replies on fd 4; copy the pipe ends above
        # 10 first so that neither dup2 can clobber the other end
        def remap() -> None:
            high_r = fcntl.fcntl(to_browser_r, fcntl.F_DUPFD_CLOEXEC, 10)
            high_w = fcntl.fcntl(from_browser_w, fcntl.F_DUPFD_CLOEXEC, 10)
            os.dup2(high_r, 3)
            os.dup2(high_w, 4)

        args = [
            binary,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-extensions",
            "--mute-audio",
            "--hide-scrollbars",
            f"--user-data-dir={user_data_dir}",
            "--remote-debugging-pipe",
            "about:blank",
        ]
        # stderr to a file: a pipe nobody reads could fill and stall the browser
        self.stderr = open(Path(user_data_dir) / "stderr.txt", "w+b")
        self.proc = subprocess.Popen(
            args, preexec_fn=remap, close_fds=False, stdout=subprocess.DEVNULL, stderr=self.stderr
        )
        os.close(to_browser_r)
        os.close(from_browser_w)
        self._buffer = b""
        self._next_id = 0
        self.events: list[dict] = []

    def send(
        self, method: str, params: dict | None = None, session: str | None = None, timeout_s: float = 30.0
    ) -> dict:
        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = session
        os.write(self._w, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + timeout_s
        while True:
            reply = self._read(deadline)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self.events.append(reply)

    def wait_for(self, method: str, timeout_s: float = 30.0) -> dict:
        for event in self.events:
            if event.get("method") == method:
                return event
        deadline = time.monotonic() + timeout_s
        while True:
            event = self._read(deadline)
            self.events.append(event)
            if event.get("method") == method:
                return event

    def _read(self, deadline: float) -> dict:
        import select

        while b"\0" not in self._buffer:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no answer from Chromium")
            ready, _, _ = select.select([self._r], [], [], left)
            if ready:
                chunk = os.read(self._r, 1 << 20)
                if not chunk:
                    self.stderr.seek(0)
                    raise RuntimeError(
                        "Chromium closed the pipe: " + self.stderr.read().decode(errors="replace")[-2000:]
                    )
                self._buffer += chunk
        message, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(message)

    def close(self) -> None:
        try:
            self.send("Browser.close", timeout_s=5)
        except Exception:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._w)
        os.close(self._r)
        self.stderr.close()


MEASURE = """
(() => Array.from(document.querySelectorAll('figure.plot')).map(f => {
  const svg = f.querySelector('svg');
  const r = (svg || f).getBoundingClientRect();
  return {id: f.id, has_svg: !!svg, width: r.width, height: r.height};
}))()
"""


def inspect_page(
    html_path: Path, screenshot_path: Path | None = None, width: int = 1280, evaluate: str | None = None
) -> dict:
    """What the page shows; `evaluate` is a JavaScript expression whose value is returned as "value". The
    full-page screenshot is taken only where a path is given (a tall page's PNG is a good part of the cost)."""
    binary = find_chromium()
    if binary is None:
        raise FileNotFoundError("no chromium binary")
    with tempfile.TemporaryDirectory(prefix="coact-chromium-") as profile:
        pipe = Pipe(binary, profile)
        try:
            target = pipe.send("Target.createTarget", {"url": "about:blank"})["targetId"]
            session = pipe.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
            for domain in ("Page", "Runtime", "Log", "Network"):
                pipe.send(f"{domain}.enable", session=session)
            pipe.send(
                "Emulation.setDeviceMetricsOverride",
                {"width": width, "height": 1000, "deviceScaleFactor": 1, "mobile": False},
                session=session,
            )
            started = time.perf_counter()
            url = Path(html_path).resolve().as_uri()
            pipe.send("Page.navigate", {"url": url}, session=session)
            pipe.wait_for("Page.loadEventFired", timeout_s=60)
            load_s = time.perf_counter() - started
            figures = pipe.send("Runtime.evaluate", {"expression": MEASURE, "returnByValue": True}, session=session)[
                "result"
            ]["value"]
            value = (
                None
                if evaluate is None
                else pipe.send("Runtime.evaluate", {"expression": evaluate, "returnByValue": True}, session=session)[
                    "result"
                ].get("value")
            )
            page_height = pipe.send(
                "Runtime.evaluate",
                {"expression": "document.documentElement.scrollHeight", "returnByValue": True},
                session=session,
            )["result"]["value"]
            if screenshot_path is not None:
                shot = pipe.send(
                    "Page.captureScreenshot",
                    {
                        "format": "png",
                        "captureBeyondViewport": True,
                        "clip": {"x": 0, "y": 0, "width": width, "height": page_height, "scale": 1},
                    },
                    session=session,
                    timeout_s=60,
                )
                Path(screenshot_path).write_bytes(base64.b64decode(shot["data"]))
            # let late console messages arrive
            pipe.send("Runtime.evaluate", {"expression": "1"}, session=session)
        finally:
            pipe.close()
    console, log, exceptions, requests = [], [], [], []
    for event in pipe.events:
        method, params = event.get("method"), event.get("params", {})
        if method == "Runtime.consoleAPICalled":
            text = " ".join(str(a.get("value", a.get("description", ""))) for a in params.get("args", []))
            console.append({"level": params.get("type"), "text": text})
        elif method == "Log.entryAdded":
            entry = params.get("entry", {})
            log.append({"level": entry.get("level"), "text": entry.get("text"), "url": entry.get("url", "")})
        elif method == "Runtime.exceptionThrown":
            exceptions.append(params.get("exceptionDetails", {}).get("text", "exception"))
        elif method == "Network.requestWillBeSent":
            request_url = params.get("request", {}).get("url", "")
            if request_url != url:
                requests.append(request_url)
    return {
        "figures": figures,
        "console": console,
        "log": log,
        "exceptions": exceptions,
        "requests": requests,
        "page_height": page_height,
        "load_s": load_s,
        "value": value,
    }
