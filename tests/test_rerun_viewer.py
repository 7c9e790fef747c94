"""A rollout recording opens in the Rerun web viewer and its plots draw (headless Chromium, CDP).

The viewer binary serves the ``.rrd`` on 127.0.0.1; Debian's ``chromium`` loads it with software
WebGL, driven over its remote-debugging port by a minimal stdlib websocket client; screenshots are
polled until the plot column shows coloured plot lines. Skipped without ``/usr/bin/chromium``.

Knobs: ``REPADAPT_VIEWER_TASK`` (default ``pendulum``; ``door`` adds the 3D scene) and
``REPADAPT_VIEWER_SCREENSHOT`` (a path to copy the final screenshot to).
"""

from __future__ import annotations

import base64
import http.client
import io
import json
import os
import shutil
import socket
import struct
import subprocess
import time
import urllib.parse
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from dataset_tools.tasks import PAIRS, get_task
from eval.rerun_log import RolloutRecorder, mujoco_handles, render_frame, rerun_binary

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
VIEWPORT = (1280, 800)
DEADLINE_S = 90.0

pytestmark = [
    pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="needs Debian's chromium"),
    pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::UserWarning"),
]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class WebSocket:
    """Just enough of RFC 6455 for the Chrome DevTools Protocol: text frames, ping, close."""

    def __init__(self, url: str, timeout: float = 30.0):
        u = urllib.parse.urlparse(url)
        self.sock = socket.create_connection((u.hostname, u.port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(
            f"GET {u.path} HTTP/1.1\r\nHost: {u.hostname}:{u.port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n".encode()
        )
        self.buf = b""
        while b"\r\n\r\n" not in self.buf:
            self.buf += self._recv()
        head, self.buf = self.buf.split(b"\r\n\r\n", 1)
        if b" 101 " not in head.split(b"\r\n")[0]:
            raise ConnectionError(head.decode(errors="replace"))
        self.last_id = 0

    def _recv(self) -> bytes:
        data = self.sock.recv(1 << 20)
        if not data:
            raise ConnectionError("websocket closed")
        return data

    def _read(self, n: int) -> bytes:
        while len(self.buf) < n:
            self.buf += self._recv()
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def _send(self, opcode: int, payload: bytes) -> None:
        n = len(payload)
        if n < 126:
            head = struct.pack(">BB", 0x80 | opcode, 0x80 | n)
        elif n < 1 << 16:
            head = struct.pack(">BBH", 0x80 | opcode, 0x80 | 126, n)
        else:
            head = struct.pack(">BBQ", 0x80 | opcode, 0x80 | 127, n)
        mask = os.urandom(4)
        masked = (np.frombuffer(payload, np.uint8) ^ np.resize(np.frombuffer(mask, np.uint8), n)).tobytes()
        self.sock.sendall(head + mask + masked)

    def receive(self) -> str:
        parts = []
        while True:
            b0, b1 = self._read(2)
            opcode, n = b0 & 0x0F, b1 & 0x7F
            if n == 126:
                (n,) = struct.unpack(">H", self._read(2))
            elif n == 127:
                (n,) = struct.unpack(">Q", self._read(8))
            mask = self._read(4) if b1 & 0x80 else None
            data = self._read(n)
            if mask:
                data = (np.frombuffer(data, np.uint8) ^ np.resize(np.frombuffer(mask, np.uint8), n)).tobytes()
            if opcode == 9:  # ping
                self._send(10, data)
                continue
            if opcode == 8:
                raise ConnectionError("websocket closed by peer")
            parts.append(data)
            if b0 & 0x80:
                return b"".join(parts).decode()

    def call(self, method: str, timeout: float = 45.0, **params) -> dict:
        """One CDP command; events in between are dropped. Gives up after ``timeout`` seconds."""
        self.last_id += 1
        self._send(1, json.dumps({"id": self.last_id, "method": method, "params": params}).encode())
        deadline = time.monotonic() + timeout
        while True:
            if time.monotonic() > deadline:
                raise TimeoutError(f"chromium did not answer {method} within {timeout:.0f} s")
            msg = json.loads(self.receive())
            if msg.get("id") == self.last_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg["result"]

    def close(self) -> None:
        self.sock.close()


def plot_pixels(png: bytes) -> tuple[int, int]:
    """(coloured pixels, hue bins with >= 200 of them) in the plot column (left 60%, no top bar)."""
    hsv = np.asarray(Image.open(io.BytesIO(png)).convert("RGB").convert("HSV")).astype(int)
    h, w, _ = hsv.shape
    region = hsv[int(0.05 * h) : int(0.95 * h), : int(0.6 * w)]
    coloured = (region[..., 1] > 60) & (region[..., 2] > 60)
    hues = np.bincount(region[..., 0][coloured] // 16, minlength=16)
    return int(coloured.sum()), int((hues >= 200).sum())


def plots_drawn(png: bytes) -> bool:
    """Loading and empty-layout pages have no coloured pixels there; drawn plots have lines of many hues."""
    pixels, hues = plot_pixels(png)
    return pixels >= 1000 and hues >= 3


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def record(task_name: str, path: Path, steps: int) -> None:
    """Two short real expert episodes with an embedding, a few frames and (MuJoCo) the 3D scene."""
    task = get_task(task_name)
    env = task.make_env(render_mode="rgb_array")
    expert = task.make_expert(env)
    rng = np.random.default_rng(0)
    pair = next((p for p in PAIRS.values() if task_name in p), (task_name, "other"))
    means = {name: rng.normal(size=8) for name in pair}
    handles = mujoco_handles(env)
    with RolloutRecorder(path, task, render=True) as recorder:
        for episode in range(2):
            obs, _ = env.reset(seed=episode)
            recorder.start_episode(episode, episode, "repadapt", list(means))
            ret = 0.0
            for step in range(steps):
                action = expert.act(obs)
                next_obs, reward, _, _, info = env.step(action)
                ret += float(reward)
                frame = render_frame(task, env) if step % 20 == 0 else None
                z = rng.normal(size=8) + means[task_name]
                recorder.log_step(step, obs, action, reward, info["is_success"], z, means, frame, handles)
                obs = next_obs
            recorder.end_episode({"seed": episode, "return": ret, "success": False, "length": steps})
    env.close()


def test_web_viewer_draws_the_plots(tmp_path):
    task_name = os.environ.get("REPADAPT_VIEWER_TASK", "pendulum")
    rrd = tmp_path / "eval.rrd"
    record(task_name, rrd, steps=50)
    binary = rerun_binary()
    subprocess.run([binary, "analytics", "disable"], capture_output=True, timeout=30, check=False)

    grpc_port, web_port, debug_port = free_port(), free_port(), free_port()
    logs = tmp_path / "logs"
    logs.mkdir()
    server = subprocess.Popen(
        [binary, "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc_port)]
        + ["--web-viewer-port", str(web_port), str(rrd)],
        stdout=subprocess.DEVNULL,
        stderr=(logs / "rerun.log").open("w"),
    )
    chromium = subprocess.Popen(
        [CHROMIUM, "--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--no-first-run"]
        + ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--mute-audio"]
        + [f"--remote-debugging-port={debug_port}", "--remote-debugging-address=127.0.0.1"]
        + [
            f"--user-data-dir={tmp_path / 'chromium'}",
            f"--window-size={VIEWPORT[0]},{VIEWPORT[1]}",
            "about:blank",
        ],
        stdout=subprocess.DEVNULL,
        stderr=(logs / "chromium.log").open("w"),
    )
    ws = None
    try:
        start = time.monotonic()
        page = None
        while page is None and time.monotonic() - start < 30:
            try:
                conn = http.client.HTTPConnection("127.0.0.1", debug_port, timeout=2)
                conn.request("GET", "/json/list")
                targets = json.loads(conn.getresponse().read())
                page = next((t for t in targets if t["type"] == "page"), None)
            except (OSError, ValueError):
                time.sleep(0.2)
        assert page is not None, "chromium's debugging port did not answer"
        ws = WebSocket(page["webSocketDebuggerUrl"])
        ws.call(
            "Emulation.setDeviceMetricsOverride",
            width=VIEWPORT[0],
            height=VIEWPORT[1],
            deviceScaleFactor=1,
            mobile=False,
        )
        source = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc_port}/proxy", safe="")
        ws.call("Page.navigate", url=f"http://127.0.0.1:{web_port}/?url={source}&renderer=webgl")

        shots, drawn_in_a_row, png = 0, 0, b""
        while time.monotonic() - start < DEADLINE_S and drawn_in_a_row < 2:
            time.sleep(3)
            png = base64.b64decode(ws.call("Page.captureScreenshot", format="png")["data"])
            shots += 1
            drawn_in_a_row = drawn_in_a_row + 1 if plots_drawn(png) else 0
        screenshot = tmp_path / "rerun_viewer.png"
        screenshot.write_bytes(png)
        target = os.environ.get("REPADAPT_VIEWER_SCREENSHOT")
        if target:
            Image.open(screenshot).convert("RGB").quantize(colors=256).save(target, optimize=True)
        assert server.poll() is None, (logs / "rerun.log").read_text()[-2000:]
        assert drawn_in_a_row >= 2, (
            f"plots not drawn after {time.monotonic() - start:.0f} s ({shots} screenshots, last "
            f"{plot_pixels(png)}); screenshot {screenshot}"
        )
    finally:
        if ws is not None:
            ws.close()
        stop(chromium)
        stop(server)
