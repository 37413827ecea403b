"""Screenshots of replays and diagrams with headless Chromium (Chrome DevTools protocol).

    python -m tools.screenshots replay out/replay.html docs/replay.png [--time 0.05]
    python -m tools.screenshots svg diagrams/paper-sim.svg docs/diagram_paper_sim.png

``HeadlessChromium`` starts the system's Chromium (``/usr/bin/chromium``, or
``$CHROMIUM``) with a fresh profile and talks to it over the DevTools
websocket (the ``websocket-client`` package, in the ``test`` extras). It
collects the page's script errors (uncaught exceptions, ``console.error``),
so the tests can assert that a replay loads cleanly.

A Meshcat replay (``Meshcat.StaticHtml``) replays its commands from embedded
``fetch("data:...")`` calls after the page loads; ``render_replay`` counts
the commands the viewer has handled and waits for all of them, then pauses
the animation at ``--time`` and captures the canvas. WebGL runs on
SwiftShader (software), so no GPU or display is needed.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.common.files import atomic_write_bytes

CHROMIUM_CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--no-default-browser-check", "--mute-audio", "--hide-scrollbars",
    "--disable-crash-reporter", "--disable-breakpad",
    # WebGL without a GPU: ANGLE on SwiftShader (Chromium no longer falls back silently).
    "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
    # data: URLs fetched from a file:// page are cross-origin otherwise.
    "--allow-file-access-from-files",
)

#: Installed before any page script: counts the Meshcat commands the viewer handles.
_COUNT_MESHCAT_COMMANDS = """
window.__meshcat_commands = 0;
Object.defineProperty(window, "MeshCat", {
  configurable: true,
  get() { return this.__meshcat_module; },
  set(module) {
    const proto = module.Viewer.prototype;
    const handle = proto.handle_command_bytearray;
    proto.handle_command_bytearray = function (bytes) {
      const result = handle.call(this, bytes);
      window.__meshcat_commands += 1;
      return result;
    };
    this.__meshcat_module = module;
  },
});
"""

_TWO_FRAMES = ("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => "
               "r(true))))")


def find_chromium() -> str | None:
    """The Chromium executable: ``$CHROMIUM``, else the first one on PATH."""
    env = os.environ.get("CHROMIUM")
    if env:
        return env if shutil.which(env) else None
    for name in CHROMIUM_CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


class BrowserError(RuntimeError):
    """Chromium failed to start, to answer, or to load the page in time."""


class HeadlessChromium:
    """One headless Chromium with one page, driven over the DevTools protocol.

    Use as a context manager; ``errors`` lists the page's script errors.
    """

    def __init__(self, width: int = 1280, height: int = 800, chromium: str | None = None,
                 timeout_s: float = 20.0):
        try:
            import websocket  # noqa: F401  (websocket-client)
        except ImportError as e:
            raise UserError("screenshots need the 'websocket-client' package: "
                            "pip install -e '.[test]'") from e
        self.chromium = chromium or find_chromium()
        if self.chromium is None:
            raise UserError("no Chromium found (install Debian's 'chromium' or set $CHROMIUM)")
        self.width, self.height, self.timeout_s = width, height, timeout_s
        self.errors: list[str] = []
        self._next_id = 0
        self._proc = None
        self._ws = None
        self._profile = None

    # --- process and connection ---------------------------------------------
    def __enter__(self) -> HeadlessChromium:
        import websocket

        self._profile = tempfile.TemporaryDirectory(prefix="drake_prosthesis_chromium_")
        profile = Path(self._profile.name)
        args = [self.chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                "--remote-debugging-port=0",
                f"--window-size={self.width},{self.height}", "about:blank"]
        self._proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL, start_new_session=True)
        try:
            port = self._wait_for_port(profile / "DevToolsActivePort")
            self._ws = websocket.create_connection(self._page_websocket(port),
                                                   timeout=self.timeout_s,
                                                   suppress_origin=True)
            for domain in ("Page", "Runtime", "Log"):
                self.call(f"{domain}.enable")
            self.call("Emulation.setDeviceMetricsOverride", width=self.width,
                      height=self.height, deviceScaleFactor=1, mobile=False)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc) -> None:
        if self._ws is not None:
            try:  # an orderly shutdown, in which Chromium reaps its own helpers
                self._ws.send(json.dumps({"id": 0, "method": "Browser.close"}))
                self._ws.close()
            except Exception:  # noqa: BLE001  (already gone)
                pass
            self._ws = None
        if self._proc is not None:
            try:
                self._proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self._proc.terminate()
                try:
                    self._proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    self._proc.kill()
                    self._proc.wait()
            self._proc = None
        if self._profile is not None:
            self._profile.cleanup()
            self._profile = None

    def _wait_for_port(self, port_file: Path) -> int:
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            if self._proc.poll() is not None:
                raise BrowserError(f"{self.chromium} exited with code {self._proc.returncode}")
            if port_file.exists():
                lines = port_file.read_text().split()
                if lines:
                    return int(lines[0])
            time.sleep(0.05)
        raise BrowserError(f"{self.chromium} did not open its DevTools port in "
                           f"{self.timeout_s:.0f} s")

    def _page_websocket(self, port: int) -> str:
        url = f"http://127.0.0.1:{port}/json/list"
        with urllib.request.urlopen(url, timeout=self.timeout_s) as response:
            targets = json.load(response)
        pages = [t for t in targets if t.get("type") == "page"]
        if not pages:
            raise BrowserError("Chromium has no page to drive")
        return pages[0]["webSocketDebuggerUrl"]

    # --- protocol ----------------------------------------------------------
    def call(self, method: str, **params):
        """Sends one command and returns its result (events meanwhile are recorded)."""
        self._next_id += 1
        my_id = self._next_id
        self._ws.send(json.dumps({"id": my_id, "method": method, "params": params}))
        while True:
            message = json.loads(self._ws.recv())
            if message.get("id") == my_id:
                if "error" in message:
                    raise BrowserError(f"{method}: {message['error'].get('message')}")
                return message.get("result", {})
            self._record_event(message)

    def _record_event(self, message: dict) -> None:
        method, params = message.get("method"), message.get("params", {})
        if method == "Runtime.exceptionThrown":
            d = params.get("exceptionDetails", {})
            text = d.get("exception", {}).get("description") or d.get("text", "exception")
            self.errors.append(f"uncaught: {text.splitlines()[0]}")
        elif method == "Runtime.consoleAPICalled" and params.get("type") == "error":
            args = " ".join(str(a.get("value", a.get("description", "")))
                            for a in params.get("args", []))
            self.errors.append(f"console.error: {args}")
        elif method == "Log.entryAdded" and params.get("entry", {}).get("level") == "error":
            entry = params["entry"]
            self.errors.append(f"{entry.get('source', 'log')}: {entry.get('text', '')}")

    def evaluate(self, expression: str, await_promise: bool = False):
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True,
                           awaitPromise=await_promise)
        if "exceptionDetails" in result:
            d = result["exceptionDetails"]
            raise BrowserError(f"script failed: {d.get('exception', {}).get('description', d)}")
        return result.get("result", {}).get("value")

    def wait_for(self, expression: str, what: str, timeout_s: float | None = None):
        """Polls ``expression`` until it is truthy; returns its value."""
        deadline = time.monotonic() + (timeout_s or self.timeout_s)
        while True:
            value = self.evaluate(expression)
            if value:
                return value
            if time.monotonic() > deadline:
                raise BrowserError(f"timed out waiting for {what}")
            time.sleep(0.05)

    def open(self, path: Path | str, before_load: str | None = None) -> None:
        """Loads a local file and waits for its load event."""
        path = Path(path)
        if not path.is_file():
            raise UserError(f"no such file: {path}")
        if before_load:
            self.call("Page.addScriptToEvaluateOnNewDocument", source=before_load)
        self.call("Page.navigate", url=path.resolve().as_uri())
        self.wait_for("document.readyState === 'complete'", f"{path} to load")

    def screenshot(self, clip: dict | None = None) -> bytes:
        """PNG of the viewport (or of ``clip``, in CSS pixels)."""
        params = {"format": "png"}
        if clip is not None:
            params.update(clip={**clip, "scale": 1}, captureBeyondViewport=True)
        return base64.b64decode(self.call("Page.captureScreenshot", **params)["data"])


# --- replays --------------------------------------------------------------------
def meshcat_command_count(html: str) -> int:
    """The commands a Meshcat static HTML replays (one embedded fetch each)."""
    return html.count('fetch("data:application/octet-binary')


def load_replay(browser: HeadlessChromium, html_path: Path | str) -> int:
    """Opens a Meshcat replay and waits until the viewer has handled every command."""
    html_path = Path(html_path)
    if not html_path.is_file():
        raise UserError(f"no such replay: {html_path}")
    expected = meshcat_command_count(html_path.read_text(errors="replace"))
    if expected == 0:
        raise UserError(f"{html_path} is not a Meshcat replay (Meshcat.StaticHtml)")
    browser.open(html_path, before_load=_COUNT_MESHCAT_COMMANDS)
    browser.wait_for(f"window.viewer !== undefined && window.__meshcat_commands >= {expected}",
                     f"the replay's {expected} Meshcat commands")
    return expected


def show_replay_at(browser: HeadlessChromium, t: float | None) -> float:
    """Pauses the replay's animation at ``t`` s (None: its end); returns the time shown."""
    shown = browser.evaluate(f"""(() => {{
        const a = viewer.animator;
        const end = Math.max(0, ...a.actions.map(x => x.getClip().duration));
        const t = {'end' if t is None else float(t)};
        a.pause();
        a.seek(Math.min(Math.max(t, 0), end));
        viewer.set_dirty();
        return Math.min(Math.max(t, 0), end);
    }})()""")
    browser.evaluate(_TWO_FRAMES, await_promise=True)
    return float(shown)


def render_replay(html_path: Path | str, png_path: Path | str, *, t: float | None = None,
                  width: int = 1280, height: int = 800) -> Path:
    """Writes a PNG of a Meshcat replay paused at ``t`` s (None: the end)."""
    with HeadlessChromium(width, height) as browser:
        load_replay(browser, html_path)
        show_replay_at(browser, t)
        png = browser.screenshot()
        if browser.errors:
            raise BrowserError(f"{html_path}: script errors: {'; '.join(browser.errors)}")
    return atomic_write_bytes(png_path, png)


# --- SVG ------------------------------------------------------------------------
def render_svg(svg_path: Path | str, png_path: Path | str, *, max_width: int = 2400) -> Path:
    """Writes a PNG of an SVG (a Graphviz diagram) at its natural size."""
    with HeadlessChromium(max_width, 800) as browser:
        browser.open(svg_path)
        box = browser.evaluate("(() => { const e = document.documentElement;"
                               " if (e.tagName.toLowerCase() !== 'svg') return null;"
                               " const r = e.getBoundingClientRect(); return [r.width, r.height];"
                               " })()")
        if not box or box[0] <= 0:
            raise UserError(f"{svg_path} is not an SVG image")
        w, h = (int(round(v)) for v in box)
        browser.call("Emulation.setDeviceMetricsOverride", width=min(w, max_width), height=h,
                     deviceScaleFactor=1, mobile=False)
        png = browser.screenshot(clip={"x": 0, "y": 0, "width": w, "height": h})
    return atomic_write_bytes(png_path, png)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.screenshots",
                                description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="kind", required=True)
    r = sub.add_parser("replay", help="PNG of a Meshcat replay HTML")
    r.add_argument("html", type=Path)
    r.add_argument("png", type=Path)
    r.add_argument("--time", type=float, default=None, help="replay time to show (s; default: end)")
    r.add_argument("--width", type=int, default=1280)
    r.add_argument("--height", type=int, default=800)
    s = sub.add_parser("svg", help="PNG of an SVG (a block diagram)")
    s.add_argument("svg", type=Path)
    s.add_argument("png", type=Path)
    args = p.parse_args(argv)
    try:
        if args.kind == "replay":
            out = render_replay(args.html, args.png, t=args.time, width=args.width,
                                height=args.height)
        else:
            out = render_svg(args.svg, args.png)
    except (UserError, BrowserError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
