#!/usr/bin/env python3
"""Opens a claimnav HTML replay in headless Chromium (Debian's `chromium`), driven over the
DevTools protocol (the `websockets` package from PyPI), and checks it:

- no script error or console error/warning, and no network request by the page (every request
  the page makes is a DevTools `Network.requestWillBeSent`: apart from the file itself there must
  be none);
- at t = 0 and at the end, each robot's marker is at the pixel where the run JSON's start and
  end put it through the page's own coordinate transform, and the screenshot has the robot's
  colour at that pixel;
- scrubbing (the page's `claimnav.seek`, what the scrub bar calls) moves every marker to the
  pose recorded at that time in the MCAP file of the same run (read with the `mcap` package);
- it measures the time to draw a frame and the frame rate while playing (printed, for
  docs/BENCHMARKS.md).

Exits 1 on any failure, and when it checked nothing.
Usage: check_html.py RUN.json FILE.html FILE.mcap [SCREENSHOT.png]
"""

import base64
import io
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from PIL import Image
from websockets.sync.client import connect

WINDOW = (1280, 1120)


def fail(msg):
    print(f"check_html: FAIL: {msg}")
    sys.exit(1)


class Page:
    """One headless Chromium with one page, over the DevTools protocol."""

    def __init__(self):
        exe = next((c for c in ("chromium", "chromium-headless-shell", "google-chrome") if shutil.which(c)), None)
        if exe is None:
            fail("no chromium on PATH (apt-get install chromium)")
        self.profile = tempfile.mkdtemp(prefix="claimnav-chromium-")
        self.proc = subprocess.Popen(
            [exe, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
             f"--user-data-dir={self.profile}", "--remote-debugging-port=0",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--no-first-run", "--disable-default-apps", "--disable-extensions",
             f"--window-size={WINDOW[0]},{WINDOW[1]}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = os.path.join(self.profile, "DevToolsActivePort")
        for _ in range(200):
            if os.path.exists(port_file) and open(port_file).read().strip():
                break
            time.sleep(0.1)
        else:
            fail("chromium did not open its DevTools port")
        port = int(open(port_file).read().split()[0])
        targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list"))
        page = next(t for t in targets if t["type"] == "page")
        self.ws = connect(page["webSocketDebuggerUrl"], max_size=64 << 20, proxy=None).__enter__()
        self.next_id = 0
        self.requests, self.problems = [], []
        for domain in ("Page", "Runtime", "Network", "Log"):
            self.call(f"{domain}.enable")
        self.call("Emulation.setDeviceMetricsOverride",
                  width=WINDOW[0], height=WINDOW[1], deviceScaleFactor=1, mobile=False)

    def on_event(self, m):
        method, p = m.get("method"), m.get("params", {})
        if method == "Network.requestWillBeSent":
            self.requests.append(p["request"]["url"])
        elif method == "Runtime.exceptionThrown":
            self.problems.append(p["exceptionDetails"].get("text", "exception") + " " +
                                 str(p["exceptionDetails"].get("exception", {}).get("description", "")))
        elif method == "Runtime.consoleAPICalled" and p["type"] in ("error", "warning", "assert"):
            self.problems.append(f"console.{p['type']}: {[a.get('value') for a in p['args']]}")
        elif method == "Log.entryAdded" and p["entry"]["level"] in ("error", "warning"):
            self.problems.append(f"log {p['entry']['level']}: {p['entry']['text']}")
        return method

    def call(self, method, **params):
        self.next_id += 1
        me = self.next_id
        self.ws.send(json.dumps({"id": me, "method": method, "params": params}))
        while True:
            m = json.loads(self.ws.recv(timeout=120))
            if m.get("id") == me:
                if "error" in m:
                    fail(f"{method}: {m['error']}")
                return m.get("result", {})
            self.on_event(m)

    def wait_for(self, event, timeout=60):
        end = time.time() + timeout
        while time.time() < end:
            m = json.loads(self.ws.recv(timeout=timeout))
            if self.on_event(m) == event:
                return
        fail(f"no {event} within {timeout} s")

    def eval(self, expr, promise=False):
        r = self.call("Runtime.evaluate", expression=expr, returnByValue=True, awaitPromise=promise)
        if "exceptionDetails" in r:
            fail(f"{expr}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def settle(self):
        """Two animation frames: whatever the page does after a layout change is done."""
        self.eval("new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))", promise=True)

    def probe(self):
        self.settle()
        p = json.loads(self.eval("document.getElementById('probe').textContent"))
        if p.get("errors"):
            fail(f"script errors: {p['errors']}")
        return p

    def screenshot(self):
        png = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
        return Image.open(io.BytesIO(png)).convert("RGB"), png

    def close(self):
        self.ws.close()
        self.proc.kill()
        self.proc.wait()
        shutil.rmtree(self.profile, ignore_errors=True)


def expected_pixel(p, xy):
    s, ox, oy = p["transform"]["s"], p["transform"]["ox"], p["transform"]["oy"]
    cx, cy = p["canvas"]
    return (cx + ox + s * xy[0], cy + oy - s * xy[1])


def colour_near(img, px, py, hex_colour, tol=60):
    want = tuple(int(hex_colour[k : k + 2], 16) for k in (1, 3, 5))
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            got = img.getpixel((int(round(px)) + dx, int(round(py)) + dy))
            if sum(abs(a - b) for a, b in zip(got, want)) <= tol:
                return True
    return False


def recorded_poses(mcap_path, robots):
    out = {i: [] for i in range(robots)}
    with open(mcap_path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        topics = [f"/robot_{i}/pose" for i in range(robots)]
        for _, channel, message, decoded in reader.iter_decoded_messages(topics=topics):
            i = int(channel.topic.split("_")[1].split("/")[0])
            out[i].append((message.log_time / 1e9, decoded.pose.position.x, decoded.pose.position.y))
    return out


def near(got, want):
    return abs(got[0] - want[0]) <= 1.5 and abs(got[1] - want[1]) <= 1.5


def main():
    if len(sys.argv) not in (4, 5):
        fail("usage: check_html.py RUN.json FILE.html FILE.mcap [SCREENSHOT.png]")
    run = json.load(open(sys.argv[1]))
    path = os.path.abspath(sys.argv[2])
    url = "file://" + path
    robots = run["robots"]
    page = Page()
    checked = 0
    try:
        page.call("Page.navigate", url=url)
        page.wait_for("Page.loadEventFired")
        page.settle()
        t_end = page.eval("claimnav.data.t[claimnav.data.t.length - 1]")
        for t, where in ((0, "start_m"), (t_end, "end_m")):
            page.eval(f"claimnav.seek({t})")
            p = page.probe()
            img, png = page.screenshot()
            if os.environ.get("CLAIMNAV_KEEP_SHOTS"):
                open(f"/tmp/shot-{where}.png", "wb").write(png)
            if len(p["markers"]) != robots:
                fail(f"t={t}: {len(p['markers'])} markers for {robots} robots")
            for i in range(robots):
                want = expected_pixel(p, run[where][i])
                if not near(p["markers"][i], want):
                    fail(f"t={t}: robot {i}'s marker at {p['markers'][i]}, its {where} is at pixel {want}")
                if not colour_near(img, want[0], want[1], p["colours"][i]):
                    fail(f"t={t}: the screenshot at robot {i}'s {where} pixel {want} is "
                         f"{img.getpixel((int(want[0]), int(want[1])))}, not its colour {p['colours'][i]}")
                checked += 1

        # Scrubbing: at a few times, every marker where the recording has the robot then.
        poses = recorded_poses(sys.argv[3], robots)
        steps = len(poses[0])
        if steps < 3:
            fail(f"the recording has {steps} poses of robot 0")
        for k in (steps // 4, steps // 2, (3 * steps) // 4):
            t = poses[0][k][0]
            page.eval(f"claimnav.seek({t})")
            p = page.probe()
            for i in range(robots):
                at = [q for q in poses[i] if abs(q[0] - t) < 1e-6]
                if not at:
                    continue
                want = expected_pixel(p, at[0][1:])
                if not near(p["markers"][i], want):
                    fail(f"t={t}: robot {i}'s marker at {p['markers'][i]}, its recorded pose at pixel {want}")
                checked += 1
        if len(sys.argv) == 5:
            page.eval(f"claimnav.seek({poses[0][steps // 2][0]})")
            _, png = page.screenshot()
            open(sys.argv[4], "wb").write(png)

        bench = page.eval("claimnav.bench()")
        fps = page.eval("claimnav.playFor(3000, 8)", promise=True)
        others = [u for u in page.requests if u != url and u.split("#")[0] != url]
        if others:
            fail(f"the page made {len(others)} network requests: {others[:5]}")
        if page.problems:
            fail(f"console: {page.problems[:5]}")
    finally:
        page.close()
    if checked == 0:
        fail("checked no marker")
    print(
        f"check_html: ok: {checked} markers checked, 0 network requests, 0 console errors; "
        f"{os.path.getsize(path) / 1e6:.2f} MB; a frame drawn in {bench['mean_ms']:.1f} ms "
        f"mean ({bench['max_ms']:.1f} ms max, {bench['frames']} frames); playing at 8x: "
        f"{fps['fps']:.0f} frames/s over {fps['frames']} frames (headless, software rendering)"
    )


if __name__ == "__main__":
    main()
