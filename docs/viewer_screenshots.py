"""Screenshots of a recording in the Rerun web viewer, in a real (headless) browser.

    python docs/viewer_screenshots.py out/all_top_left/recording.rrd --out docs/

Serves the recording with the Rerun CLI on 127.0.0.1 (``rerun --serve-web``: the web viewer
over HTTP and the recording over gRPC), opens it in headless Chromium (Debian's ``chromium``:
``apt-get install chromium``; software WebGL), waits until the viewer has drawn the recording
and the picture stops changing, and writes ``recording_viewer.png`` (1600x1000: what a user
sees the moment the file opens) plus zoomed crops of the goal view, one demonstration and one
training panel (``recording_goal.png``, ``recording_demo.png``, ``recording_training.png``).

Nothing else is loaded: the browser talks to 127.0.0.1 only, through the Chrome DevTools
protocol (needs the ``websockets`` package). A dev tool, not part of the test suite.
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from urllib.parse import quote

from websockets.sync.client import connect

WIDTH, HEIGHT = 1600, 1000
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",  # software WebGL
    "--use-angle=swiftshader",
    "--hide-scrollbars",
]
# Crops of the 1600x1000 page (x, y, width, height) in CSS px, for the blueprint of
# lfd_nemo.viz_layout.layout (goal view over training panels | demo grid), at twice the size.
CROPS = {
    "recording_goal.png": (0, 36, 542, 430),
    "recording_demo.png": (542, 36, 530, 235),
    "recording_training.png": (0, 466, 542, 340),
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(predicate, timeout: float, what: str, step: float = 0.5):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(step)
    raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")


class Page:
    """The one tab of a headless Chromium, driven over the DevTools protocol."""

    def __init__(self, ws) -> None:
        self.ws = ws
        self.next_id = 0

    def call(self, method: str, **params):
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv(timeout=120))
            if msg.get("id") == self.next_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def screenshot(self, clip: tuple[int, int, int, int] | None = None, scale: float = 1) -> bytes:
        params: dict = {"format": "png"}
        if clip is not None:
            x, y, w, h = clip
            params["clip"] = {"x": x, "y": y, "width": w, "height": h, "scale": scale}
        return base64.b64decode(self.call("Page.captureScreenshot", **params)["data"])


def serve(recording: Path, log) -> tuple[subprocess.Popen, str]:
    """Start ``rerun --serve-web`` on 127.0.0.1; returns the process and the viewer's URL."""
    grpc, web = free_port(), free_port()
    cmd = [sys.executable, "-m", "rerun", "--serve-web", "--bind", "127.0.0.1"]
    cmd += ["--port", str(grpc), "--web-viewer-port", str(web), str(recording)]
    # its own process group: `python -m rerun` runs the CLI binary as a child, which must go too
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)

    def up() -> bool:
        try:
            with socket.create_connection(("127.0.0.1", web), timeout=1):
                return True
        except OSError:
            return False

    wait_for(up, 180, "the Rerun web viewer to listen")
    source = quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
    return proc, f"http://127.0.0.1:{web}/?url={source}&renderer=webgl"


def browser(chromium: str, profile: Path, url: str, log) -> tuple[subprocess.Popen, str]:
    """Chromium showing `url`; returns the process and its tab's DevTools address."""
    cmd = [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}"]
    cmd += [f"--window-size={WIDTH},{HEIGHT}", "--remote-debugging-port=0", url]
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    port_file = profile / "DevToolsActivePort"
    wait_for(lambda: port_file.is_file() and port_file.read_text().strip(), 60, "Chromium")
    port = int(port_file.read_text().split()[0])

    def page_url() -> str | None:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json") as r:
            pages = [t for t in json.load(r) if t.get("type") == "page"]
        return pages[0]["webSocketDebuggerUrl"] if pages else None

    return proc, wait_for(page_url, 30, "Chromium's tab")


def changed(a: bytes, b: bytes) -> float:
    """Fraction of pixels that differ between two PNG screenshots."""
    import cv2
    import numpy as np

    pa, pb = (cv2.imdecode(np.frombuffer(x, np.uint8), cv2.IMREAD_COLOR) for x in (a, b))
    if pa is None or pb is None or pa.shape != pb.shape:
        return 1.0
    return float(np.mean(np.any(pa != pb, axis=2)))


def settle(page: Page, timeout: float, quiet: float = 5.0) -> bytes:
    """Screenshots until two taken `quiet` seconds apart agree (the viewer has drawn it all).

    "Agree" allows 0.05 % of the pixels to differ (the viewer's latency readout, a cursor).
    """
    end = time.monotonic() + timeout
    last = page.screenshot()
    while time.monotonic() < end:
        time.sleep(quiet)
        shot = page.screenshot()
        if len(shot) > 50_000 and changed(shot, last) < 5e-4:  # a loading page is a tiny PNG
            return shot
        last = shot
    print(f"warning: the page still changed after {timeout:.0f} s", file=sys.stderr)
    return last


def shoot(page: Page, args: argparse.Namespace) -> None:
    """The full-page screenshot once the viewer has settled, then the zoomed crops."""
    page.call(
        "Emulation.setDeviceMetricsOverride",
        width=WIDTH,
        height=HEIGHT,
        deviceScaleFactor=1,
        mobile=False,
    )
    (args.out / "recording_viewer.png").write_bytes(settle(page, args.timeout))
    written = ["recording_viewer.png"]
    if not args.no_crops:
        for name, clip in CROPS.items():
            (args.out / name).write_bytes(page.screenshot(clip, scale=2))
            written.append(name)
    print(f"wrote {', '.join(written)} to {args.out}")


def stop(proc: subprocess.Popen) -> None:
    """End a process started here in its own group, and whatever else of that group is left."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(10)
    except (ProcessLookupError, subprocess.TimeoutExpired):
        pass
    time.sleep(0.5)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path)
    parser.add_argument("--out", type=Path, default=Path("docs"), help="folder for the PNGs")
    parser.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    parser.add_argument("--timeout", type=float, default=300.0, help="seconds to wait (at most)")
    parser.add_argument("--no-crops", action="store_true", help="only the full-page screenshot")
    args = parser.parse_args(argv)
    if not Path(args.chromium).is_file():
        parser.error(f"no Chromium at {args.chromium}: apt-get install chromium")
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="viewer-shots-") as tmp:
        tmp = Path(tmp)
        log = open(tmp / "log.txt", "w")  # noqa: SIM115 - open for the processes' lifetime
        server = chrome = None
        try:
            server, url = serve(args.recording.resolve(), log)
            chrome, devtools = browser(args.chromium, tmp / "profile", url, log)
            with connect(devtools, max_size=64 * 2**20, open_timeout=30) as ws:
                shoot(Page(ws), args)
        except Exception:
            log.flush()
            sys.stderr.write(re.sub(r"\n{3,}", "\n\n", (tmp / "log.txt").read_text()[-4000:]))
            raise
        finally:
            for proc in (chrome, server):
                if proc is not None:
                    stop(proc)
            log.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
