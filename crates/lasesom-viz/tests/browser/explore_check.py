"""Checks a lasesom REPORT.html in headless Chromium, driven over the Chrome
DevTools protocol on a pipe (--remote-debugging-pipe): Python's standard
library only, no network, no browser download.

    python explore_check.py --chromium /usr/bin/chromium --page REPORT.html \
        --screenshot shot.png [--timeout 60]

Loads the page from file://, then with real input events (CDP
Input.dispatchMouseEvent): hovers a point and checks that its shape is drawn
and its sample index shown; clicks the two end points of a precomputed plan
and checks the plan table and paths; moves the semantic slider; plays the
trajectory. Saves a screenshot. Prints one JSON object with what it found and
exits 0 when every check passed and the console stayed free of errors, else 1
(2 when Chromium could not be driven at all).
"""

import argparse
import base64
import json
import os
import pathlib
import select
import shutil
import subprocess
import sys
import tempfile
import time


class Cdp:
    """A CDP connection over Chromium's fds 3 (commands) and 4 (replies)."""

    def __init__(self, chromium, user_dir, timeout):
        self.deadline = time.monotonic() + timeout
        cmd_r, self.cmd_w = os.pipe()
        self.res_r, res_w = os.pipe()

        def child_fds():
            a, b = os.dup(cmd_r), os.dup(res_w)
            os.dup2(a, 3)
            os.dup2(b, 4)

        args = [
            chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
            "--no-first-run", "--no-default-browser-check", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage",
            "--disable-extensions", "--hide-scrollbars", "--mute-audio",
            "--user-data-dir=" + user_dir, "--remote-debugging-pipe",
            "--window-size=1400,1300", "about:blank",
        ]
        self.log = open(os.path.join(user_dir, "chromium.log"), "wb")
        self.proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=self.log,
                                     stderr=self.log, close_fds=False, preexec_fn=child_fds)
        os.close(cmd_r)
        os.close(res_w)
        self.buf = b""
        self.next_id = 0
        self.events = []

    def _read_message(self):
        while b"\0" not in self.buf:
            left = self.deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no reply from Chromium before the deadline")
            ready, _, _ = select.select([self.res_r], [], [], min(left, 1.0))
            if ready:
                chunk = os.read(self.res_r, 1 << 20)
                if not chunk:
                    raise RuntimeError("Chromium closed the debugging pipe")
                self.buf += chunk
        msg, self.buf = self.buf.split(b"\0", 1)
        return json.loads(msg)

    def send(self, method, params=None, session=None):
        self.next_id += 1
        msg = {"id": self.next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self.cmd_w, json.dumps(msg).encode() + b"\0")
        while True:
            m = self._read_message()
            if m.get("id") == self.next_id:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m.get("result", {})
            self.events.append(m)

    def wait_event(self, method, seconds):
        end = min(self.deadline, time.monotonic() + seconds)
        seen = 0
        while time.monotonic() < end:
            for m in self.events[seen:]:
                if m.get("method") == method:
                    return m
            seen = len(self.events)
            saved = self.deadline
            self.deadline = end
            try:
                self.events.append(self._read_message())
            except TimeoutError:
                break
            finally:
                self.deadline = saved
        return None

    def pump(self, seconds):
        """Collects events for `seconds`."""
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return
            ready, _, _ = select.select([self.res_r], [], [], left)
            if not ready:
                return
            chunk = os.read(self.res_r, 1 << 20)
            if not chunk:
                return
            self.buf += chunk
            while b"\0" in self.buf:
                msg, self.buf = self.buf.split(b"\0", 1)
                self.events.append(json.loads(msg))

    def close(self):
        try:
            os.write(self.cmd_w, json.dumps({"id": 0, "method": "Browser.close"}).encode() + b"\0")
            self.proc.wait(timeout=10)
        except Exception:
            self.proc.kill()
            self.proc.wait()
        self.log.close()


def console_errors(events):
    out = []
    for m in events:
        p = m.get("params", {})
        if m.get("method") == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            out.append("console." + p["type"] + ": " + " ".join(
                str(a.get("value", a.get("description", ""))) for a in p.get("args", [])))
        elif m.get("method") == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            out.append("exception: " + d.get("exception", {}).get("description", d.get("text", "")))
        elif m.get("method") == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            e = p["entry"]
            out.append("log: " + e.get("text", "") + " " + e.get("url", ""))
    return out


def run(args):
    user_dir = tempfile.mkdtemp(prefix="lasesom-chromium-")
    cdp = Cdp(args.chromium, user_dir, args.timeout)
    result = {"checks": {}}
    try:
        targets = []
        for _ in range(50):
            targets = [t for t in cdp.send("Target.getTargets")["targetInfos"] if t["type"] == "page"]
            if targets:
                break
            time.sleep(0.1)
        if not targets:
            targets = [{"targetId": cdp.send("Target.createTarget", {"url": "about:blank"})["targetId"]}]
        sid = cdp.send("Target.attachToTarget", {"targetId": targets[0]["targetId"], "flatten": True})["sessionId"]
        s = lambda method, params=None: cdp.send(method, params, sid)
        for domain in ("Runtime", "Log", "Page"):
            s(domain + ".enable")
        s("Emulation.setDeviceMetricsOverride", {"width": 1400, "height": 1300, "deviceScaleFactor": 1, "mobile": False})
        url = pathlib.Path(args.page).resolve().as_uri()
        t0 = time.monotonic()
        s("Page.navigate", {"url": url})
        if cdp.wait_event("Page.loadEventFired", 30) is None:
            raise TimeoutError("the page did not load in 30 s")
        result["load_seconds"] = round(time.monotonic() - t0, 3)

        def js(expr):
            r = s("Runtime.evaluate", {"expression": expr, "returnByValue": True, "awaitPromise": True})
            if "exceptionDetails" in r:
                raise RuntimeError(f"evaluating {expr!r}: {r['exceptionDetails'].get('text')}")
            return r["result"].get("value")

        def mouse(kind, x, y, button="none", clicks=0):
            s("Input.dispatchMouseEvent", {"type": kind, "x": x, "y": y, "button": button, "clickCount": clicks})

        def click(x, y):
            mouse("mouseMoved", x, y)
            mouse("mousePressed", x, y, "left", 1)
            mouse("mouseReleased", x, y, "left", 1)

        checks = result["checks"]
        checks["ready"] = js("document.body.getAttribute('data-ready')") == "1"
        info = js("({points: lasesomExplore.points, plans: lasesomExplore.planEnds})")
        result["points"] = info["points"]

        # hover: the point whose circle is drawn last is on top
        target = info["points"] - 1
        x, y = js(f"lasesomExplore.pointClientXY({target})")
        mouse("mouseMoved", x - 30, y - 30)
        mouse("mouseMoved", x, y)
        hover = js("""({hovered: lasesomExplore.state.hovered,
            drawn: document.querySelectorAll('#shape-view .shape-el').length,
            text: document.getElementById('hover-info').textContent})""")
        result["hover"] = hover
        sample = js(f"lasesomExplore.sampleIndex({target})")
        checks["hover_shape_drawn"] = hover["hovered"] == target and hover["drawn"] > 0
        checks["hover_shows_sample_index"] = f"sample {sample} " in hover["text"]

        # pick the two end points of the first plan
        if info["plans"]:
            a, b = info["plans"][0]
            for i in (a, b):
                x, y = js(f"lasesomExplore.pointClientXY({i})")
                click(x, y)
            plan = js("""({rows: document.querySelectorAll('#plan-table tr').length,
                paths: document.querySelectorAll('#plan-layer .plan-path').length,
                text: document.getElementById('plan-info').textContent,
                shown: lasesomExplore.state.plan})""")
            result["plan"] = plan
            checks["plan_shown"] = plan["shown"] is not None and plan["rows"] >= 2 and plan["paths"] >= 1

        # semantic slider: the last step of the first dimension
        if js("!!document.getElementById('semantic-slider')"):
            sem = js("""(() => { const s = document.getElementById('semantic-slider');
                s.value = s.max; s.dispatchEvent(new Event('input'));
                return {drawn: document.querySelectorAll('#semantic-view .shape-el').length,
                        text: document.getElementById('semantic-info').textContent}; })()""")
            result["semantic"] = sem
            checks["semantic_drawn"] = sem["drawn"] > 0 and "offset" in sem["text"]

        # trajectory player: press play, let it run, press again to pause
        if js("!!document.getElementById('trace-play')"):
            x, y = js("(() => { const e = document.getElementById('trace-play'); e.scrollIntoView({block: 'center'}); const b = e.getBoundingClientRect(); return [b.left + b.width / 2, b.top + b.height / 2]; })()")
            click(x, y)
            cdp.pump(0.8)
            frame = js("lasesomExplore.state.frame")
            click(x, y)
            result["trace"] = {"frame_after_play": frame, "text": js("document.getElementById('trace-info').textContent")}
            checks["trace_plays"] = frame > 0

        # hover again so that the screenshot shows a shape, then save it
        js("window.scrollTo(0, 0)")
        x, y = js(f"lasesomExplore.pointClientXY({target})")
        mouse("mouseMoved", x, y)
        cdp.pump(0.2)
        height = js("Math.ceil(document.documentElement.scrollHeight)")
        shot = s("Page.captureScreenshot", {"format": "png", "captureBeyondViewport": True,
                                            "clip": {"x": 0, "y": 0, "width": 1400, "height": min(height, 2400), "scale": 1}})
        png = base64.b64decode(shot["data"])
        pathlib.Path(args.screenshot).write_bytes(png)
        result["screenshot"] = {"path": args.screenshot, "bytes": len(png)}
        checks["screenshot_saved"] = png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10000

        cdp.pump(0.2)
        result["console_errors"] = console_errors(cdp.events)
        checks["no_console_errors"] = not result["console_errors"]
    finally:
        cdp.close()
        result["chromium_log_tail"] = (pathlib.Path(user_dir) / "chromium.log").read_text(errors="replace")[-1500:]
        shutil.rmtree(user_dir, ignore_errors=True)
    result["ok"] = all(result["checks"].values()) and len(result["checks"]) >= 5
    return result


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--chromium", required=True)
    ap.add_argument("--page", required=True)
    ap.add_argument("--screenshot", required=True)
    ap.add_argument("--timeout", type=float, default=60.0)
    args = ap.parse_args()
    if not os.path.isfile(args.page):
        print(json.dumps({"ok": False, "error": f"no page at {args.page}"}))
        return 2
    try:
        result = run(args)
    except Exception as e:  # report, do not hang or trace back unreadably
        print(json.dumps({"ok": False, "error": f"{type(e).__name__}: {e}"}))
        return 2
    print(json.dumps(result))
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
