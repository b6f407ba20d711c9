"""A screenshot of the real rerun viewer on a recording: its web viewer in headless Chromium, driven by Playwright.
Makes the README's picture; needs no display and no GPU (Chromium draws with its software WebGL, SwiftShader).

    pip install playwright==1.66.1            # the Python driver only: it drives the system's Chromium
    apt-get install chromium                  # Debian's; or --chromium PATH
    python tools/viewer_screenshot.py runs/recordings/mug_in_drawer-mindmap-s0-ep1000000.rrd \
        --out docs/images/viewer_mug_in_drawer.png

The web viewer loads the file over HTTP and plays the episode once; the screenshot is taken when the page has
stopped changing (loaded and played to the end: the final map, the whole path and the outcome), or after --wait.
"""
from __future__ import annotations

import argparse
import functools
import http.server
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from urllib.parse import quote

from mindmap.view import viewer_command

CHROMIUM_FLAGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-quic",
                  "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync"]


class CorsHandler(http.server.SimpleHTTPRequestHandler):
    """Serves the recording to the viewer's page, which is on another port (so another origin)."""

    def end_headers(self):
        self.send_header("Access-Control-Allow-Origin", "*")
        super().end_headers()

    def log_message(self, *args):
        pass


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port: int, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise SystemExit(f"the web viewer did not open port {port} within {timeout_s:.0f} s")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("recording", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--size", default="1600x900", help="window size WxH (default 1600x900)")
    parser.add_argument("--wait", type=float, default=300.0, help="seconds at most for the page to settle")
    parser.add_argument("--chromium", default="/usr/bin/chromium")
    args = parser.parse_args(argv)
    from playwright.sync_api import sync_playwright
    width, height = (int(v) for v in args.size.split("x"))
    files = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(CorsHandler,
                                                                                directory=args.recording.parent))
    threading.Thread(target=files.serve_forever, daemon=True).start()
    http_port = free_port()
    viewer = subprocess.Popen(viewer_command([], True, http_port, free_port()), stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)  # its group: the binary it starts too
    data_url = f"http://127.0.0.1:{files.server_port}/{quote(args.recording.name)}"
    url = f"http://127.0.0.1:{http_port}?url={quote(data_url, safe='')}"
    try:
        wait_for_port(http_port)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=args.chromium, args=CHROMIUM_FLAGS)
            page = browser.new_page(viewport={"width": width, "height": height})
            page.goto(url)
            start, last = time.monotonic(), None
            while time.monotonic() - start < args.wait:
                time.sleep(5)
                shot = page.screenshot()
                if shot == last:
                    break
                last = shot
            settled = time.monotonic() - start
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_bytes(last)
            browser.close()
    finally:
        os.killpg(viewer.pid, signal.SIGTERM)  # python -m rerun and the viewer binary it runs
        viewer.wait(timeout=10)
        files.shutdown()
    print(f"wrote {args.out} after {settled:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
