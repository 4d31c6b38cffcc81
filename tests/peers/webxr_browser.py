"""Drives a real headless Chromium at ds4d's web teleop page, with a scripted XR device.

The browser is driven over the DevTools protocol on --remote-debugging-pipe (fd 3: commands
into the browser, fd 4: responses and events out of it, NUL-terminated JSON); there is no
debugging port and no network other than the page's own URL. Before the page's own script
runs, window.DS4D_XR_PROVIDER is set to a scripted XR device: frames at --rate-hz from a
worker's timer (not requestAnimationFrame), the first --no-pose-frames without a pose, then a
pose on a horizontal circle (x = cx + r cos wt, z = cz + r sin wt, y = cy, fixed orientation),
the trigger 0 for the first half of the run then ramping to 1 over --ramp-s, and the squeeze
(move) held from --move-from-s to --move-until-s; --nan-frames puts NaNs in some positions.
After --seconds the session ends by itself. The Start button is clicked with a real Input
event (a genuine user activation). With --device phone the page's own controls are driven
instead, by touch: the hold-to-move button is held over the same interval and the gripper
slider is dragged from open to closed over the same ramp. --native-xr injects nothing and
reports what the page's own navigator.xr path shows (headless Chromium has no immersive
session, so the page must say so).

Usage:
  webxr_browser.py URL [--seconds 6] [--rate-hz 90] [--radius 0.1] [--period-s 4]
                   [--device vr|phone] [--cert-spki-hash B64 | --ignore-certificate-errors]
                   [--chromium PATH] [--chromium-arg FLAG ...]

Prints one JSON object on stdout: {"frames": [...], "sent": n, "dropped": n, "console": [...],
"exceptions": [...], "chromium_version": ..., "user_activation": bool, "native_webxr": {...},
"inputs": [...], "page": {...}}; frames are the provider's ({t_ms, p, trigger, squeeze, nan},
p null for a frame without a pose), inputs the driver's touches (wall-clock t_ms). Exits 1 if
the page threw, no pose message was sent or the Start click was no user activation; 2 if
chromium is missing or the page did not load.
"""

import argparse
import base64
import fcntl
import json
import math
import os
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time

PROVIDER_JS = r"""
(() => {
  const P = __PARAMS__;
  const rec = { frames: [], started: false, ended: false, activation: null, mode: null };
  window.__ds4dXR = rec;
  window.DS4D_XR_PROVIDER = {
    isSessionSupported(mode) { return Promise.resolve(true); },
    start(mode, onFrame, onEnd) {
      rec.mode = mode;
      rec.activation = navigator.userActivation ? navigator.userActivation.isActive : null;
      rec.started = true;
      console.log("ds4d-test: scripted XR session", mode, "user activation", rec.activation);
      const period = 1000 / P.rate_hz, w = 2 * Math.PI / P.period_s;
      const t0 = performance.now();
      let next = t0, last = -1e9, timer = null, worker = null, done = false, k = 0;
      const end = () => {
        if (done) return;
        done = true; clearTimeout(timer); if (worker) worker.terminate(); rec.ended = true;
        console.log("ds4d-test: scripted XR session ends");
        onEnd();
      };
      const frame = () => {
        if (done) return;
        const now = performance.now(), s = (now - t0) / 1000;
        if (s >= P.seconds) { end(); return; }
        if (now - last < period / 2) return; // two ticks queued behind a busy moment: one frame
        last = now;
        const p = [P.cx + P.radius * Math.cos(w * s), P.cy, P.cz + P.radius * Math.sin(w * s)];
        const half = P.seconds / 2;
        const vr = P.device === "vr";
        const trigger = vr && s >= half ? Math.min(1, (s - half) / P.ramp_s) : 0;
        const squeeze = vr && s >= P.move_from_s && s < P.move_until_s;
        const i = k++ - P.no_pose_frames; // index among the frames with a pose
        const bad = i >= 50 && i % 20 === 10 && (i - 50) / 20 < P.nan_frames;
        if (bad) p[1] = NaN; // the page sends it as null, the server must reject it
        const pose = i < 0 ? null : { position: p, orientation: P.q };
        const t_ms = performance.timeOrigin + now;
        rec.frames.push({ t_ms, p: pose && p, trigger, squeeze, nan: bad });
        onFrame({ t_ms, pose, trigger, squeeze });
      };
      // The clock ticks in a worker: the page's own timers are held back by Blink's scheduler
      // for ~100 ms after a touchstart, which a real XR frame loop is not.
      const clock = `let next = performance.now(); const tick = () => { postMessage(0);
        next += ${period}; const now = performance.now(); if (next < now - ${period}) next = now;
        setTimeout(tick, Math.max(0, next - performance.now())); }; tick();`;
      const timeoutClock = (why) => {
        rec.clock = "setTimeout (" + why + ")";
        const tick = () => {
          next += period;
          const now = performance.now();
          if (next < now - period) next = now; // far behind (a stall): no burst
          timer = setTimeout(tick, Math.max(0, next - performance.now()));
          frame();
        };
        timer = setTimeout(tick, 0);
      };
      try {
        worker = new Worker(URL.createObjectURL(new Blob([clock], { type: "text/javascript" })));
        worker.onmessage = frame;
        // a Content-Security-Policy without worker-src blob: refuses it asynchronously
        worker.onerror = () => {
          worker = null;
          if (!done) timeoutClock("the page's policy refused a worker");
        };
        rec.clock = "worker";
      } catch (e) {
        timeoutClock(String(e));
      }
      return Promise.resolve({ end });
    },
  };
})();
"""

RECT_JS = r"""
(() => {
  const e = document.getElementById(%s);
  if (!e) return null;
  const r = e.getBoundingClientRect();
  return { x: r.left + r.width / 2, y: r.top + r.height / 2, left: r.left, right: r.right,
           disabled: !!e.disabled, hidden: r.width === 0 };
})()
"""

PAGE_JS = r"""
(() => {
  const t = (id) => { const e = document.getElementById(id); return e ? e.textContent : null; };
  return { conn: t("conn"), xr: t("xrstate"), msg: t("msg"), move: t("move"), status: t("status"),
           fps: t("fps"), stats: window.DS4D_STATS || null, rec: window.__ds4dXR || null,
           provider: typeof window.DS4D_XR_PROVIDER };
})()
"""

NATIVE_XR_JS = r"""
(async () => {
  if (!navigator.xr) return { present: false, secure_context: window.isSecureContext };
  const r = { present: true, secure_context: window.isSecureContext };
  for (const m of ["immersive-vr", "immersive-ar", "inline"]) {
    try { r[m] = await navigator.xr.isSessionSupported(m); } catch (e) { r[m] = String(e); }
  }
  return r;
})()
"""


def note(*a):
    print("webxr_browser:", *a, file=sys.stderr, flush=True)


class Fail(Exception):
    def __init__(self, code, msg):
        super().__init__(msg)
        self.code = code


class Cdp:
    """The DevTools protocol over the two pipes; events are handled while waiting."""

    def __init__(self, wfd, rfd, on_event):
        self.wfd, self.rfd, self.on_event = wfd, rfd, on_event
        self.q = queue.Queue()
        self.next_id = 0
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        buf = b""
        while True:
            try:
                chunk = os.read(self.rfd, 1 << 16)
            except OSError:
                chunk = b""
            if not chunk:
                self.q.put(None)
                return
            buf += chunk
            *msgs, buf = buf.split(b"\0")
            for m in msgs:
                try:
                    self.q.put(json.loads(m))
                except ValueError:
                    note("ignoring an unparsable DevTools message:", m[:200])

    def _handle(self, deadline):
        try:
            m = self.q.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            return None
        if m is None:
            raise Fail(2, "chromium closed the DevTools pipe (crashed?)")
        if "method" in m:
            self.on_event(m)
        return m

    def call(self, method, params=None, session=None, timeout=30.0):
        self.next_id += 1
        mid = self.next_id
        msg = {"id": mid, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        data = json.dumps(msg).encode() + b"\0"
        while data:
            data = data[os.write(self.wfd, data) :]
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self._handle(deadline)
            if m is not None and m.get("id") == mid:
                if "error" in m:
                    raise Fail(2, f"{method} failed: {m['error']}")
                return m.get("result", {})
        raise Fail(2, f"no answer to {method} within {timeout} s")

    def pump(self, seconds):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self._handle(deadline)


def find_chromium(explicit):
    if explicit:
        return explicit if shutil.which(explicit) else None
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        if shutil.which(name):
            return shutil.which(name)
    return None


def parse_args():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("url", help="the page, e.g. https://127.0.0.1:PORT/?token=T")
    ap.add_argument("--seconds", type=float, default=6.0, help="length of the XR session")
    ap.add_argument("--rate-hz", type=float, default=90.0, help="XR frame rate")
    ap.add_argument(
        "--device",
        choices=("vr", "phone"),
        default="vr",
        help="which page the server serves; phone drives the on-screen controls",
    )
    ap.add_argument("--radius", type=float, default=0.1, help="circle radius, m")
    ap.add_argument("--period-s", type=float, default=4.0, help="time for one circle, s")
    ap.add_argument(
        "--center",
        type=float,
        nargs=3,
        default=(0.0, 1.0, -0.4),
        metavar=("CX", "CY", "CZ"),
        help="circle centre in the reference space, m",
    )
    ap.add_argument(
        "--tilt-deg",
        type=float,
        default=0.0,
        help="fixed orientation: a rotation about x (0: identity)",
    )
    ap.add_argument(
        "--ramp-s",
        type=float,
        default=1.0,
        help="the trigger ramps 0 -> 1 over this, from half the run on",
    )
    ap.add_argument("--move-from-s", type=float, default=0.5, help="move (squeeze) held from")
    ap.add_argument("--move-until-s", type=float, default=None, help="... until (default: end)")
    ap.add_argument(
        "--no-pose-frames",
        type=int,
        default=3,
        help="the first N frames have no pose (the page must send nothing for them)",
    )
    ap.add_argument(
        "--nan-frames",
        type=int,
        default=0,
        help="N frames (every 20th from the 50th) with a NaN in the position",
    )
    ap.add_argument(
        "--native-xr",
        action="store_true",
        help="inject nothing: check the page's own WebXR path says why it cannot start",
    )
    ap.add_argument(
        "--cert-spki-hash",
        action="append",
        default=[],
        help="base64 SHA-256 of the server certificate's SPKI, trusted for this run",
    )
    ap.add_argument(
        "--ignore-certificate-errors",
        action="store_true",
        help="trust any certificate (cruder than --cert-spki-hash)",
    )
    ap.add_argument("--chromium", help="the browser binary (default: chromium on PATH)")
    ap.add_argument("--chromium-arg", action="append", default=[], help="an extra browser flag")
    ap.add_argument("--screenshot", help="save a PNG of the page mid-run here")
    ap.add_argument(
        "--settle-s", type=float, default=0.7, help="wait after the session ends before collecting"
    )
    a = ap.parse_args()
    if a.move_until_s is None:
        a.move_until_s = a.seconds + 1.0
    return a


def browser_flags(a, profile):
    flags = [
        "--headless=new",
        f"--user-data-dir={profile}",
        "--remote-debugging-pipe",
        "--no-first-run",
        "--no-default-browser-check",
        "--no-proxy-server",
        "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE localhost, EXCLUDE 127.0.0.1",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-domain-reliability",
        "--disable-sync",
        "--disable-extensions",
        "--disable-default-apps",
        "--disable-breakpad",
        "--disable-features=Translate,MediaRouter,OptimizationHints",
        "--disable-background-timer-throttling",
        "--disable-renderer-backgrounding",
        "--disable-backgrounding-occluded-windows",
        "--mute-audio",
        "--window-size=1024,768",
    ]
    if os.geteuid() == 0:
        flags.append("--no-sandbox")  # chromium refuses to start as root with its sandbox
    if a.cert_spki_hash:
        flags.append("--ignore-certificate-errors-spki-list=" + ",".join(a.cert_spki_hash))
    if a.ignore_certificate_errors:
        flags.append("--ignore-certificate-errors")
    return flags + a.chromium_arg


class Run:
    def __init__(self, a):
        self.a = a
        self.console, self.exceptions, self.inputs = [], [], []
        self.fingers = {}  # touch id -> (x, y) of the fingers now down
        self.loaded = False
        self.crashed = None
        self.proc = None
        self.profile = tempfile.mkdtemp(prefix="ds4d-chromium-")
        self.log_path = os.path.join(self.profile, "chromium-stderr.log")

    # ---- events -----------------------------------------------------------------------------
    def on_event(self, m):
        method, p = m["method"], m.get("params", {})
        if method == "Runtime.consoleAPICalled":
            text = " ".join(self._arg(x) for x in p.get("args", []))
            self.console.append(
                {
                    "source": "console",
                    "level": p.get("type"),
                    "text": text,
                    "t_ms": p.get("timestamp"),
                }
            )
        elif method == "Log.entryAdded":
            e = p.get("entry", {})
            self.console.append(
                {
                    "source": "log:" + e.get("source", ""),
                    "level": e.get("level"),
                    "text": e.get("text"),
                    "url": e.get("url"),
                    "t_ms": e.get("timestamp"),
                }
            )
        elif method == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            self.exceptions.append(
                {
                    "text": d.get("text"),
                    "description": (d.get("exception") or {}).get("description"),
                    "url": d.get("url"),
                    "line": d.get("lineNumber"),
                    "column": d.get("columnNumber"),
                }
            )
        elif method == "Page.loadEventFired":
            self.loaded = True
        elif method in ("Inspector.targetCrashed", "Target.targetCrashed"):
            self.crashed = method

    @staticmethod
    def _arg(x):
        if "value" in x:
            v = x["value"]
            return v if isinstance(v, str) else json.dumps(v)
        return x.get("unserializableValue") or x.get("description") or x.get("type", "?")

    # ---- browser ----------------------------------------------------------------------------
    def launch(self, exe):
        cmd_r, cmd_w = os.pipe()  # we write commands, the browser reads them on fd 3
        res_r, res_w = os.pipe()  # the browser writes on fd 4, we read
        # Copies above fd 10, so that placing them at 3 and 4 in the child cannot clobber either.
        hi_r, hi_w = (fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 10) for fd in (cmd_r, res_w))

        def child_fds():
            os.dup2(hi_r, 3)  # dup2 makes them inheritable; everything else is close-on-exec
            os.dup2(hi_w, 4)

        argv = [exe] + browser_flags(self.a, self.profile) + ["about:blank"]
        note("starting", " ".join(argv))
        with open(self.log_path, "wb") as err:
            self.proc = subprocess.Popen(
                argv,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=err,
                close_fds=False,
                preexec_fn=child_fds,
                start_new_session=True,
            )
        for fd in (cmd_r, res_w, hi_r, hi_w):
            os.close(fd)
        return Cdp(cmd_w, res_r, self.on_event)

    def stop(self):
        if self.proc and self.proc.poll() is None and getattr(self, "cdp", None):
            try:  # politely first: the browser then reaps its own renderers
                self.cdp.call("Browser.close", timeout=3)
            except (Fail, OSError):
                pass
            try:
                self.proc.wait(3)
            except subprocess.TimeoutExpired:
                pass
        if self.proc and self.proc.poll() is None:
            for sig, wait in ((signal.SIGTERM, 3), (signal.SIGKILL, 3)):
                try:
                    os.killpg(self.proc.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    self.proc.wait(wait)
                    break
                except subprocess.TimeoutExpired:
                    pass
        if self.proc:  # also stragglers of the group (renderers, crashpad) once the browser is gone
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass

    def chromium_log_tail(self, n=15):
        try:
            with open(self.log_path, errors="replace") as f:
                lines = [ln for ln in f if "dbus" not in ln]  # dbus noise: no bus in containers
            return "".join(lines[-n:])
        except OSError:
            return ""

    # ---- page helpers -----------------------------------------------------------------------
    def eval(self, expr, await_promise=False):
        r = self.cdp.call(
            "Runtime.evaluate",
            {"expression": expr, "returnByValue": True, "awaitPromise": await_promise},
            self.sid,
        )
        if "exceptionDetails" in r:
            raise Fail(2, f"evaluating in the page failed: {r['exceptionDetails'].get('text')}")
        return r.get("result", {}).get("value")

    def rect(self, elem_id):
        return self.eval(RECT_JS % json.dumps(elem_id))

    def touch(self, kind, points):
        self.cdp.call(
            "Input.dispatchTouchEvent",
            {
                "type": kind,
                "touchPoints": [
                    {"x": x, "y": y, "id": i, "radiusX": 8, "radiusY": 8, "force": 1}
                    for i, (x, y) in points.items()
                ],
            },
            self.sid,
        )

    def mark(self, action):  # called just before the action's input events are sent
        self.inputs.append({"t_ms": time.time() * 1000, "action": action})

    def click(self, r):
        x, y = r["x"], r["y"]
        if self.a.device == "phone":
            self.touch("touchStart", {1: (x, y)})
            self.touch("touchEnd", {})
        else:
            base = {"x": x, "y": y, "button": "left", "clickCount": 1}
            for ev in (
                {"type": "mouseMoved", "x": x, "y": y},
                {**base, "type": "mousePressed", "buttons": 1},
                {**base, "type": "mouseReleased", "buttons": 0},
            ):
                self.cdp.call("Input.dispatchMouseEvent", ev, self.sid)

    def screenshot(self):
        if self.a.screenshot:
            png = self.cdp.call("Page.captureScreenshot", {"format": "png"}, self.sid)["data"]
            with open(self.a.screenshot, "wb") as f:
                f.write(base64.b64decode(png))

    def start_button(self):
        r = self.rect("start")
        return r if r and not r["disabled"] else None

    def xr_checked(self):
        p = self.eval(PAGE_JS)
        return p if p["xr"] != "checking" else None

    def wait_for(self, what, cond, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            v = cond()
            if v:
                return v
            self.cdp.pump(0.05)
        raise Fail(2, f"timed out waiting for {what}; page: {json.dumps(self.eval(PAGE_JS))[:600]}")

    # ---- the run ----------------------------------------------------------------------------
    def main(self, exe):
        a = self.a
        self.cdp = cdp = self.launch(exe)
        version = cdp.call("Browser.getVersion", timeout=30)
        target = cdp.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        attached = cdp.call("Target.attachToTarget", {"targetId": target, "flatten": True})
        self.sid = attached["sessionId"]
        for m in ("Runtime.enable", "Page.enable", "Log.enable", "Inspector.enable"):
            cdp.call(m, None, self.sid)
        if a.device == "phone":
            cdp.call(
                "Emulation.setDeviceMetricsOverride",
                {"width": 412, "height": 915, "deviceScaleFactor": 2, "mobile": True},
                self.sid,
            )
            touch = {"enabled": True, "maxTouchPoints": 5}
            cdp.call("Emulation.setTouchEmulationEnabled", touch, self.sid)
        half = math.radians(a.tilt_deg) / 2
        params = {
            "device": a.device,
            "rate_hz": a.rate_hz,
            "seconds": a.seconds,
            "radius": a.radius,
            "period_s": a.period_s,
            "cx": a.center[0],
            "cy": a.center[1],
            "cz": a.center[2],
            "q": [math.sin(half), 0.0, 0.0, math.cos(half)],
            "ramp_s": a.ramp_s,
            "move_from_s": a.move_from_s,
            "move_until_s": a.move_until_s,
            "no_pose_frames": a.no_pose_frames,
            "nan_frames": a.nan_frames,
        }
        if not a.native_xr:
            cdp.call(
                "Page.addScriptToEvaluateOnNewDocument",
                {"source": PROVIDER_JS.replace("__PARAMS__", json.dumps(params))},
                self.sid,
            )
        nav = cdp.call("Page.navigate", {"url": a.url}, self.sid)
        if nav.get("errorText"):
            hint = ""
            if "CERT" in nav["errorText"]:
                hint = " (pass --cert-spki-hash or --ignore-certificate-errors)"
            raise Fail(2, f"loading {a.url} failed: {nav['errorText']}{hint}")
        self.wait_for("the page's load event", lambda: self.loaded, 20)
        native = self.eval(NATIVE_XR_JS, await_promise=True)
        if a.native_xr:
            return self.native_only(version, native)
        if self.eval("typeof window.__ds4dXR") != "object":
            raise Fail(2, "the scripted XR provider was not injected")
        start = self.wait_for("an enabled Start button", self.start_button, 10)
        self.mark("start_click")
        self.click(start)
        t0 = time.monotonic()
        self.wait_for("the XR session to start", lambda: self.eval("window.__ds4dXR.started"), 5)
        note("XR session started; running", a.seconds, "s")
        if a.device == "phone":
            self.drive_phone(t0)
        else:
            self.cdp.pump(max(0.0, t0 + 0.75 * a.seconds - time.monotonic()))
            self.screenshot()
        self.wait_for(
            "the XR session to end",
            lambda: self.eval("window.__ds4dXR.ended"),
            max(0.0, a.seconds - (time.monotonic() - t0)) + 5,
        )
        cdp.pump(a.settle_s)
        page = self.eval(PAGE_JS)
        if self.fingers:
            self.mark("all_up")
            self.touch("touchEnd", {})  # lift any finger still down
            self.fingers.clear()
        return self.result(version, native, page)

    def native_only(self, version, native):
        """No scripted device: the page's own provider over navigator.xr decides."""
        self.wait_for("the page's XR check", self.xr_checked, 10)
        self.cdp.pump(self.a.settle_s)
        return self.result(version, native, self.eval(PAGE_JS))

    def result(self, version, native, page):
        rec = page.pop("rec", None) or {}
        stats = page.get("stats") or {}
        return {
            "frames": rec.get("frames", []),
            "sent": stats.get("sent", 0),
            "dropped": stats.get("dropped", 0),
            "console": self.console,
            "exceptions": self.exceptions,
            "chromium_version": version.get("product"),
            "user_agent": version.get("userAgent"),
            "user_activation": rec.get("activation"),
            "xr_clock": rec.get("clock"),
            "native_webxr": native,
            "inputs": self.inputs,
            "page": page,
            "crashed": self.crashed,
        }

    def drive_phone(self, t0):
        """Touch the page's controls on the script's schedule, timed from the Start tap."""
        a = self.a
        at = lambda s: self.cdp.pump(max(0.0, t0 + s - time.monotonic()))  # noqa: E731
        hold, grip = self.rect("hold"), self.rect("grip")
        fingers = self.fingers
        at(a.move_from_s)
        fingers[1] = (hold["x"], hold["y"])
        self.mark("hold_down")
        self.touch("touchStart", fingers)
        at(a.seconds / 2)
        # Second finger: drag the gripper slider from its open end to its closed end.
        lo, hi = grip["left"] + 4, grip["right"] - 4
        fingers[2] = (lo, grip["y"])
        self.mark("grip_down")
        self.touch("touchStart", fingers)
        steps = max(1, int(a.ramp_s * 30))
        for k in range(1, steps + 1):
            at(a.seconds / 2 + a.ramp_s * k / steps)
            fingers[2] = (lo + (hi - lo) * k / steps, grip["y"])
            self.touch("touchMove", fingers)
        del fingers[2]  # lift the slider finger, the hold finger stays down
        self.mark("grip_up")
        self.touch("touchMove" if fingers else "touchEnd", fingers)
        self.screenshot()
        if a.move_until_s < a.seconds:
            at(a.move_until_s)
            self.mark("hold_up")
            self.touch("touchEnd", {})
            fingers.clear()


def main():
    a = parse_args()
    exe = find_chromium(a.chromium)
    if not exe:
        note(
            "chromium not found (Debian: apt-get install -y --no-install-recommends chromium;"
            " or pass --chromium PATH)"
        )
        return 2

    def on_signal(sig, _frame):
        raise SystemExit(128 + sig)

    for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(s, on_signal)
    run = Run(a)
    try:
        out = run.main(exe)
    except Fail as e:
        note("FAILED:", e)
        if run.exceptions:
            note("page exceptions:", json.dumps(run.exceptions))
        note("chromium's stderr ends:\n" + run.chromium_log_tail())
        return e.code
    finally:
        for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            signal.signal(s, signal.SIG_IGN)  # a second signal must not cut the cleanup short
        run.stop()
        shutil.rmtree(run.profile, ignore_errors=True)
    print(json.dumps(out))
    problems = []
    if out["exceptions"]:
        problems.append(
            f"the page threw {len(out['exceptions'])} exception(s): "
            + "; ".join(str(x["description"] or x["text"]) for x in out["exceptions"])
        )
    if not out["sent"] and not a.native_xr:
        problems.append(f"the page sent no pose message (page: {json.dumps(out['page'])[:400]})")
    if out["user_activation"] is False:
        problems.append("the Start click was not a user activation")
    if out["crashed"]:
        problems.append("the page crashed")
    for p in problems:
        note("FAILED:", p)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
