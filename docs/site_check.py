"""Open the built site in headless Chromium: screenshots, and the search box at work.

    make docs && python docs/site_check.py      # needs chromium; serves site/ on 127.0.0.1

Writes ``docs/img/site_index.png`` (the home page) and ``docs/img/site_api.png`` (the
API reference of ``import torquemin``) from ``file://`` URLs, as a reader opening
``site/index.html`` from disk sees them. Then it checks the search: Material's search
runs in a web worker, which Chromium does not start for a page opened from ``file://``
(the box then stays at "Initializing search"), so for that check the script serves
``site/`` with ``python -m http.server`` bound to 127.0.0.1 (nothing leaves the machine),
types a query into the box through the DevTools protocol, prints the results found
and saves them as ``docs/img/site_search.png``.
Exit status 1 if the search finds nothing.
"""

from __future__ import annotations

import base64
import json
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from websockets.sync.client import connect

ROOT = Path(__file__).resolve().parent.parent
SITE = ROOT / "site"
IMG = ROOT / "docs" / "img"
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
QUERY = "mbpbr"


def screenshot(url: str, out: Path) -> None:
    """One screenshot of ``url`` at 1200 x 900 px."""
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}",
                        f"--screenshot={out}", "--window-size=1200,900",
                        "--virtual-time-budget=3000", url],
                       check=True, capture_output=True, timeout=120)
    print(f"wrote {out}")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class DevTools:
    """A minimal DevTools-protocol client over one page's websocket."""

    def __init__(self, ws):
        self.ws = ws
        self.next_id = 0

    def call(self, method: str, **params):
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            message = json.loads(self.ws.recv())
            if message.get("id") == self.next_id:
                if "error" in message:
                    raise RuntimeError(message["error"])
                return message.get("result", {})

    def evaluate(self, expression: str):
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return result["result"].get("value")


def search_check(out: Path | None = None) -> list[str]:
    """Serve site/ on 127.0.0.1, type ``QUERY`` into the search box, return the titles
    of the results (and screenshot them into ``out``)."""
    port, debug = free_port(), free_port()
    server = subprocess.Popen([sys.executable, "-m", "http.server", str(port), "--bind",
                               "127.0.0.1", "--directory", str(SITE)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    profile = tempfile.mkdtemp()
    browser = subprocess.Popen([CHROMIUM, *FLAGS, f"--user-data-dir={profile}",
                                f"--remote-debugging-port={debug}", "--window-size=1200,900",
                                "about:blank"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(100):
            try:
                targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{debug}/json"))
                break
            except OSError:
                time.sleep(0.1)
        page = next(t for t in targets if t["type"] == "page")
        with connect(page["webSocketDebuggerUrl"], max_size=None) as ws:
            return _search(DevTools(ws), port, out)
    finally:
        browser.terminate()
        server.terminate()
        browser.wait(timeout=10)
        server.wait(timeout=10)
        shutil.rmtree(profile, ignore_errors=True)


def _search(tools: DevTools, port: int, out: Path | None) -> list[str]:
    """Type ``QUERY`` into the search box of the served home page; the result titles."""
    tools.call("Page.enable")
    tools.call("Page.navigate", url=f"http://127.0.0.1:{port}/index.html")
    time.sleep(2.0)
    tools.evaluate("document.querySelector('label[for=__search]').click()")
    tools.evaluate("document.querySelector('input[data-md-component=search-query]')"
                   ".focus()")
    tools.call("Input.insertText", text=QUERY)
    titles: list[str] = []
    for _ in range(50):  # the worker builds the index, then answers
        time.sleep(0.2)
        titles = tools.evaluate(
            "[...document.querySelectorAll('.md-search-result__item h1, "
            ".md-search-result__item h2')].map(e => e.textContent.trim())") or []
        if titles:
            break
    meta = tools.evaluate("document.querySelector('.md-search-result__meta')"
                          "?.textContent") or ""
    print(f"search {QUERY!r} over http://127.0.0.1:{port}/: {meta.strip()}; "
          f"first results: {titles[:5]}")
    if out is not None:
        data = tools.call("Page.captureScreenshot", format="png")["data"]
        out.write_bytes(base64.b64decode(data))
        print(f"wrote {out}")
    return titles


def main() -> int:
    if not (SITE / "index.html").exists():
        print("no site/index.html: run `make docs` first", file=sys.stderr)
        return 2
    screenshot((SITE / "index.html").as_uri(), IMG / "site_index.png")
    screenshot((SITE / "api" / "index.html").as_uri(), IMG / "site_api.png")
    titles = search_check(IMG / "site_search.png")
    return 0 if titles else 1


if __name__ == "__main__":
    sys.exit(main())
