"""Checks of the HTML pages torquemin writes: that every resource is inside the page
(:func:`external_resources`, pure Python), and that the page renders offline in a
headless Chromium with no console error and no network request (:func:`render`).

Used by the tests and by ``docs/make_screenshots.py`` (the README's screenshot is taken
by the same check). Chromium is found at ``/usr/bin/chromium`` (or the
``TORQUEMIN_CHROMIUM`` environment variable); WebGL runs in software through
SwiftShader.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from html.parser import HTMLParser
from pathlib import Path

__all__ = ["external_resources", "find_chromium", "render", "Rendered", "CHROMIUM_FLAGS",
           "canvas_content", "problems"]

#: The part of a 1200 x 800 screenshot of a 3-D page between its overlay panels
#: (left, top, right, bottom) [px], and the page's background colour (RGB).
CANVAS_BOX = (250, 150, 900, 700)
BACKGROUND = (0xee, 0xf1, 0xf4)

#: Flags that give WebGL through SwiftShader in headless Chromium, keep the browser's own
#: background traffic down and resolve no host at all.
CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--disable-features=OptimizationGuideModelDownloading,OptimizationHintsFetching,"
    "OptimizationTargetPrediction,MediaRouter",
    "--host-resolver-rules=MAP * ~NOTFOUND", "--enable-logging=stderr", "--v=0",
    "--hide-scrollbars",
)

#: Tags that load a resource from their URL attributes.
_URL_ATTRS = ("src", "href", "data", "poster", "srcset", "action", "formaction",
              "background")


class _Parser(HTMLParser):
    """Every tag with its attributes, and the text of each script and style."""

    def __init__(self):
        super().__init__()
        self.tags: list[tuple[str, dict]] = []
        self.scripts: list[tuple[dict, str]] = []
        self.styles: list[str] = []
        self._in: tuple[str, dict, list] | None = None

    def handle_starttag(self, tag, attrs):
        attrs = {k: (v or "") for k, v in attrs}
        self.tags.append((tag, attrs))
        if tag in ("script", "style"):
            self._in = (tag, attrs, [])
        for key in ("style",):
            if key in attrs:
                self.styles.append(attrs[key])

    def handle_data(self, data):
        if self._in:
            self._in[2].append(data)

    def handle_endtag(self, tag):
        if self._in and tag == self._in[0]:
            kind, attrs, parts = self._in
            if kind == "script":
                self.scripts.append((attrs, "".join(parts)))
            else:
                self.styles.append("".join(parts))
            self._in = None


def _big_script(scripts: list[tuple[dict, str]]) -> str | None:
    """The inlined three.js (the script that starts with its licence comment)."""
    for _, js in scripts:
        if js.lstrip().startswith("/* three.js"):
            return js
    return None


def external_resources(text: str) -> list[str]:
    """What in the HTML ``text`` would load something from outside the page: a
    resource tag or URL attribute that is not a ``data:`` URI, a stylesheet ``url(...)``
    or ``@import``, module loading in a script, or a script of the page's own (not the
    inlined three.js, whose loaders the page never calls) that fetches. Plain links
    (``<a href>``) are navigation, not resources, and are allowed. Empty when the
    page is self-contained."""
    parser = _Parser()
    parser.feed(text)
    problems = []
    for tag, attrs in parser.tags:
        if tag in ("link", "iframe", "object", "embed", "base", "frame"):
            problems.append(f"<{tag}> loads an external resource")
        for name in _URL_ATTRS:
            value = attrs.get(name, "").strip()
            if not value or (tag == "a" and name == "href"):
                continue
            if not value.startswith(("data:", "#")):
                problems.append(f"<{tag} {name}={value[:80]!r}>")
        if tag == "script" and attrs.get("type") not in (None, "", "application/json"):
            problems.append(f"<script type={attrs.get('type')!r}>")
    for css in parser.styles:
        for m in re.finditer(r"url\(\s*['\"]?([^)'\"]*)|@import", css):
            if not (m.group(0) != "@import" and m.group(1).startswith("data:")):
                problems.append(f"stylesheet loads {m.group(0)[:80]!r}")
    three = _big_script(parser.scripts)
    for attrs, js in parser.scripts:
        if attrs.get("type") == "application/json":
            continue
        if re.search(r"^\s*(import|export)\b", js, re.M):
            problems.append("a script has static module syntax (import/export)")
        if re.search(r"\bimport\s*\(", js):
            problems.append("a script calls import()")
        if re.search(r"importScripts|new\s+Worker|navigator\.sendBeacon", js):
            problems.append("a script starts a worker or sends a beacon")
        if js is not three and re.search(
                r"\bfetch\s*\(|XMLHttpRequest|WebSocket|EventSource|https?://", js):
            problems.append("a script of the page reaches out (fetch, XHR, socket or URL)")
        if js is not three and re.search(r"Loader\b", js):
            problems.append("a script of the page uses a three.js loader")
    return problems


def find_chromium() -> Path | None:
    """The Chromium executable (``TORQUEMIN_CHROMIUM`` or ``/usr/bin/chromium``), or
    ``None``."""
    for candidate in (os.environ.get("TORQUEMIN_CHROMIUM"), "/usr/bin/chromium"):
        if candidate and Path(candidate).is_file():
            return Path(candidate)
    return None


@dataclass
class Rendered:
    """What headless Chromium made of a page."""
    body: str  # the <body ...> start tag of the DOM after the page ran
    console: list[str]  # console lines that look like errors
    requests: list[str]  # URLs of the requests the page made (the browser's own excluded)
    screenshot: Path | None
    stderr: str = field(repr=False, default="")

    @property
    def status(self) -> str | None:
        m = re.search(r'data-status="([^"]*)"', self.body)
        return m.group(1) if m else None

    @property
    def page_errors(self) -> str | None:
        m = re.search(r'data-errors="([^"]*)"', self.body)
        return m.group(1) if m else None


def _page_requests(netlog: Path) -> list[str]:
    """URLs of the requests a page made: those whose initiator is an origin (a
    ``file://`` page has ``null``) or whose network isolation key is the file's; the
    browser's own have ``not an origin``."""
    try:
        data = json.loads(netlog.read_text())
    except (OSError, ValueError):  # chromium may leave the log unterminated
        text = netlog.read_text() if netlog.is_file() else ""
        data = json.loads(text.rstrip().rstrip(",") + "]}") if text else {"events": [],
                                                                           "constants": {}}
    names = {v: k for k, v in data.get("constants", {}).get("logEventTypes", {}).items()}
    urls: dict[int, str] = {}
    from_page: set[int] = set()
    for event in data.get("events", []):
        kind, params = names.get(event.get("type")), event.get("params") or {}
        source = event.get("source", {}).get("id")
        if "url" in params:
            urls.setdefault(source, params["url"])
        if kind == "URL_REQUEST_START_JOB":
            nik = str(params.get("network_isolation_key", ""))
            if params.get("initiator", "not an origin") != "not an origin" or "file://" in nik:
                from_page.add(source)
    return sorted(urls.get(s, f"source {s}") for s in from_page)


def _console_problems(stderr: str) -> list[str]:
    """Console lines (chromium logs every level as INFO:CONSOLE) that read as errors;
    SwiftShader's ReadPixels stall notice (from the screenshot) is not one."""
    lines = [ln for ln in stderr.splitlines() if ":CONSOLE" in ln]
    return [ln for ln in lines if re.search(r"Uncaught|Error|error|Failed|THREE\.", ln)
            and "GL Driver Message" not in ln]


def render(page: str | os.PathLike, *, fragment: str = "", screenshot: str | os.PathLike
           | None = None, size: tuple[int, int] = (1200, 800), budget_ms: int = 2500,
           timeout_s: float = 240.0, chromium: str | os.PathLike | None = None) -> Rendered:
    """Open ``page`` (a file) in headless Chromium with no network, let it run for
    ``budget_ms`` of virtual time [ms], and return its DOM's body tag, the console
    errors, the requests it made and (if ``screenshot`` is a path) a PNG of the window
    ``size`` [px]. ``fragment`` is appended to the URL (``#t=0.5&paused``)."""
    exe = Path(chromium) if chromium else find_chromium()
    if exe is None:
        raise FileNotFoundError("no chromium (install it with `apt-get install chromium`, "
                                "or set TORQUEMIN_CHROMIUM)")
    tmp = Path(tempfile.mkdtemp(prefix="torquemin-chromium-"))
    try:
        netlog = tmp / "net.json"
        shot = Path(screenshot) if screenshot else tmp / "shot.png"
        url = Path(page).resolve().as_uri() + (("#" + fragment.lstrip("#")) if fragment else "")
        cmd = [str(exe), *CHROMIUM_FLAGS, f"--user-data-dir={tmp / 'profile'}",
               f"--window-size={size[0]},{size[1]}", f"--virtual-time-budget={budget_ms}",
               f"--log-net-log={netlog}", "--dump-dom", f"--screenshot={shot}", url]
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
        body = re.search(r"<body[^>]*>", out.stdout)
        return Rendered(body=body.group(0) if body else "", console=_console_problems(out.stderr),
                        requests=_page_requests(netlog),
                        screenshot=Path(screenshot) if screenshot else None, stderr=out.stderr)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def canvas_content(screenshot: str | os.PathLike, box: tuple[int, int, int, int] = CANVAS_BOX,
                   background: tuple[int, int, int] = BACKGROUND) -> tuple[int, float]:
    """``(distinct colours, share of pixels away from the background)`` in ``box`` of a
    screenshot: a blank canvas has a handful of colours and a share near 0."""
    import numpy as np
    from PIL import Image  # pillow: a dependency of matplotlib

    image = np.asarray(Image.open(screenshot).convert("RGB"))
    left, top, right, bottom = box
    pixels = image[top:bottom, left:right].reshape(-1, 3).astype(int)
    away = np.abs(pixels - np.array(background)).sum(axis=1) > 40
    return int(len(np.unique(pixels, axis=0))), float(away.mean())


def problems(seen: Rendered, *, webgl: bool = False, screenshot: str | os.PathLike | None = None,
             min_colours: int = 200, min_share: float = 0.03) -> list[str]:
    """What is wrong with a rendered page: no DOM, console errors, requests, and for
    a 3-D page (``webgl``) a status other than ``rendered``, errors the page caught,
    or a canvas with at most ``min_colours`` colours or ``min_share`` of non-background
    pixels in ``screenshot``. Empty when the page is fine."""
    out = []
    if not seen.body:
        out.append("no DOM dumped: " + seen.stderr[-500:])
    out += [f"console: {line}" for line in seen.console]
    out += [f"request: {url}" for url in seen.requests]
    if webgl:
        if seen.status != "rendered":
            out.append(f"status {seen.status!r}, not 'rendered'")
        if seen.page_errors:
            out.append(f"page errors: {seen.page_errors}")
        if screenshot is not None:
            colours, share = canvas_content(screenshot)
            if colours <= min_colours or share <= min_share:
                out.append(f"canvas nearly blank: {colours} colours, {100 * share:.1f} % "
                           "of pixels away from the background")
    return out
