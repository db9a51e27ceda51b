"""Load a page in headless Chromium and report what a person would see go wrong.

:func:`load_page` starts Debian's ``chromium`` headless with ``--remote-debugging-port=0``, speaks the
DevTools protocol over a websocket (a minimal RFC 6455 client on the standard library: text frames,
client masking, no extensions) to 127.0.0.1 only, navigates to the page, waits for its load event and
for the network to go quiet, and returns the console errors, uncaught exceptions, failed resource
loads, HTTP errors and a full-page PNG screenshot. Used by tests/report only.
"""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
import socket
import struct
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlparse

__all__ = ["chromium", "PageLoad", "load_page"]


def chromium() -> str | None:
    """The Chromium binary (``chromium`` or ``chromium-browser`` on PATH), ``None`` when not installed."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


class _WebSocket:
    def __init__(self, url: str, timeout: float) -> None:
        u = urlparse(url)
        if u.hostname not in ("127.0.0.1", "localhost"):
            raise ValueError(f"refusing a non-local DevTools address {url!r}")
        self.sock = socket.create_connection((u.hostname, u.port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        req = (
            f"GET {u.path} HTTP/1.1\r\nHost: {u.hostname}:{u.port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
        )
        self.sock.sendall(req.encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("DevTools closed the connection during the handshake")
            head += chunk
        status, _, rest = head.partition(b"\r\n\r\n")
        if b" 101 " not in status.split(b"\r\n")[0]:
            raise ConnectionError(f"DevTools handshake failed: {status[:80]!r}")
        self.buf = rest

    def _frame(self) -> tuple[int, bytes] | None:
        """``(first byte, payload)`` of the first whole frame in the buffer (consumed), else ``None``."""
        buf = self.buf
        if len(buf) < 2:
            return None
        n, at = buf[1] & 0x7F, 2
        if n == 126:
            if len(buf) < 4:
                return None
            n, at = struct.unpack(">H", buf[2:4])[0], 4
        elif n == 127:
            if len(buf) < 10:
                return None
            n, at = struct.unpack(">Q", buf[2:10])[0], 10
        if len(buf) < at + n:
            return None
        self.buf = buf[at + n :]
        return buf[0], buf[at : at + n]

    def send(self, text: str) -> None:
        data = text.encode()
        head = bytes([0x81])
        n = len(data)
        if n < 126:
            head += bytes([0x80 | n])
        elif n < 1 << 16:
            head += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            head += bytes([0x80 | 127]) + struct.pack(">Q", n)
        mask = os.urandom(4)
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    def recv(self) -> str:
        """The next text message; a socket timeout leaves the buffer whole (call again)."""
        message = b""
        while True:
            frame = self._frame()
            if frame is None:
                chunk = self.sock.recv(1 << 16)
                if not chunk:
                    raise ConnectionError("DevTools closed the connection")
                self.buf += chunk
                continue
            b0, payload = frame
            op = b0 & 0x0F
            if op == 0x8:
                raise ConnectionError("DevTools closed the websocket")
            if op in (0x9, 0xA):  # ping / pong: ignored
                continue
            message += payload
            if b0 & 0x80:
                return message.decode()

    def close(self) -> None:
        self.sock.close()


@dataclass
class PageLoad:
    """What loading a page showed: ``errors`` (console errors, exceptions, failed loads; empty when clean),
    ``requests`` (every URL the page asked for), ``screenshot`` (PNG bytes), ``title`` and ``log`` (all
    console / log entries)."""

    errors: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)
    screenshot: bytes = b""
    title: str = ""
    log: list[str] = field(default_factory=list)
    values: dict[str, object] = field(default_factory=dict)


def load_page(
    path: Path,
    width: int = 1200,
    max_height: int = 12000,
    timeout: float = 60.0,
    height: int = 900,
    evaluate: dict[str, str] | None = None,
    full_page: bool = True,
) -> PageLoad:
    """Open ``path`` (a local HTML file) in headless Chromium (see the module docstring) in a ``width`` x
    ``height`` window; ``evaluate``: JavaScript expressions whose values (``PageLoad.values``) are read once the
    page is loaded, before the screenshot; ``full_page``: the screenshot holds the whole page (else the window)."""
    exe = chromium()
    if exe is None:
        raise FileNotFoundError("chromium is not installed")
    profile = tempfile.mkdtemp(prefix="layoutmvs-chromium-")
    log = open(Path(profile) / "stderr.txt", "w+", encoding="utf-8", errors="replace")  # noqa: SIM115
    proc = subprocess.Popen(
        [
            exe,
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-extensions",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            f"--user-data-dir={profile}/data",
            "--remote-debugging-address=127.0.0.1",
            "--remote-debugging-port=0",
            f"--window-size={width},{height}",
            "about:blank",
        ],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=log,  # a file, not a pipe: chromium's chatter can never fill a pipe and block it
    )
    ws = None
    try:
        deadline = time.monotonic() + timeout
        port = None
        while port is None:
            m = re.search(r"DevTools listening on ws://127\.0\.0\.1:(\d+)/", Path(log.name).read_text(errors="replace"))
            if m:
                port = int(m.group(1))
            elif proc.poll() is not None:
                raise RuntimeError(f"chromium exited ({proc.returncode}) before it opened DevTools")
            elif time.monotonic() > deadline:
                raise TimeoutError("chromium did not open DevTools in time")
            else:
                time.sleep(0.05)
        # a page target: the tab chromium opened on about:blank
        import urllib.request

        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:  # local only
            targets = json.loads(r.read().decode())
        page_url = next(t["webSocketDebuggerUrl"] for t in targets if t.get("type") == "page")
        ws = _WebSocket(page_url, timeout=timeout)
        return _drive(ws, path, width, max_height, deadline, height, evaluate or {}, full_page)
    finally:
        if ws is not None:
            ws.close()
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()
        shutil.rmtree(profile, ignore_errors=True)


def _drive(
    ws: _WebSocket,
    path: Path,
    width: int,
    max_height: int,
    deadline: float,
    height: int = 900,
    evaluate: dict[str, str] | None = None,
    full_page: bool = True,
) -> PageLoad:
    out = PageLoad()
    counter = iter(range(1, 1 << 30))
    results: dict[int, dict] = {}
    state = {"loaded": False, "pending": set(), "last": time.monotonic()}

    def event(msg: dict) -> None:
        method, p = msg.get("method"), msg.get("params", {})
        if method == "Runtime.consoleAPICalled":
            text = " ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", []))
            out.log.append(f"console.{p.get('type')}: {text}")
            if p.get("type") in ("error", "assert"):
                out.errors.append(f"console error: {text}")
        elif method == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            out.errors.append(f"uncaught: {d.get('exception', {}).get('description') or d.get('text')}")
        elif method == "Log.entryAdded":
            e = p.get("entry", {})
            out.log.append(f"log.{e.get('level')}: {e.get('text')} {e.get('url', '')}")
            if e.get("level") == "error":
                out.errors.append(f"log error: {e.get('text')} {e.get('url', '')}".strip())
        elif method == "Network.requestWillBeSent":
            out.requests.append(p.get("request", {}).get("url", ""))
            state["pending"].add(p.get("requestId"))  # type: ignore[union-attr]
            state["last"] = time.monotonic()
        elif method == "Network.loadingFailed":
            out.errors.append(f"failed to load: {p.get('errorText')} ({p.get('requestId')})")
            state["pending"].discard(p.get("requestId"))  # type: ignore[union-attr]
            state["last"] = time.monotonic()
        elif method == "Network.loadingFinished":
            state["pending"].discard(p.get("requestId"))  # type: ignore[union-attr]
            state["last"] = time.monotonic()
        elif method == "Network.responseReceived":
            status = p.get("response", {}).get("status", 0)
            url = p.get("response", {}).get("url", "")
            if url.startswith("http") and int(status) >= 400:
                out.errors.append(f"HTTP {status}: {url}")
        elif method == "Page.loadEventFired":
            state["loaded"] = True

    def call(method: str, **params: object) -> dict:
        i = next(counter)
        ws.send(json.dumps({"id": i, "method": method, "params": params}))
        while i not in results:
            if time.monotonic() > deadline:
                raise TimeoutError(f"DevTools: no answer to {method}")
            msg = json.loads(ws.recv())
            if "id" in msg:
                results[msg["id"]] = msg
            else:
                event(msg)
        res = results.pop(i)
        if "error" in res:
            raise RuntimeError(f"DevTools {method}: {res['error']}")
        return res.get("result", {})

    for domain in ("Runtime", "Log", "Network", "Page"):
        call(f"{domain}.enable")
    call("Network.setCacheDisabled", cacheDisabled=True)
    call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
    call("Page.navigate", url=path.resolve().as_uri())
    ws.sock.settimeout(0.25)
    while not (state["loaded"] and not state["pending"] and time.monotonic() - state["last"] > 0.5):
        if time.monotonic() > deadline:
            raise TimeoutError("the page did not finish loading in time")
        try:
            msg = json.loads(ws.recv())
        except TimeoutError:
            continue
        if "id" in msg:
            results[msg["id"]] = msg
        else:
            event(msg)
    ws.sock.settimeout(max(deadline - time.monotonic(), 1.0))
    broken = call(
        "Runtime.evaluate",
        expression="Array.from(document.images).filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.src)",
        returnByValue=True,
    )
    for src in broken.get("result", {}).get("value", []) or []:
        out.errors.append(f"image not shown: {src}")
    out.title = call("Runtime.evaluate", expression="document.title", returnByValue=True)["result"].get("value", "")
    for key, expression in (evaluate or {}).items():
        out.values[key] = call("Runtime.evaluate", expression=expression, returnByValue=True)["result"].get("value")
    if full_page:
        scroll = call("Runtime.evaluate", expression="document.documentElement.scrollHeight", returnByValue=True)
        h = min(int(scroll["result"].get("value", height)), max_height)
        call("Emulation.setDeviceMetricsOverride", width=width, height=h, deviceScaleFactor=1, mobile=False)
    shot = call("Page.captureScreenshot", format="png", captureBeyondViewport=True)
    out.screenshot = base64.b64decode(shot["data"])
    return out
