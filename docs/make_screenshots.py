"""The README's screenshot of the Panda's 3-D page, taken by the same headless-Chromium
check as the tests (no console error, no network request, a canvas that is not blank).

Writes the page of scenario ``panda_line`` (hold 0, 1 s) with four methods (MTN, MTND,
MBP, MBPBR; MBPBR needs DAQP, ``torquemin[qp]``) and ``docs/img/panda_3d.png`` at t = 0.97 s (MTN over its limits)
on MTN; prints the page's size. Run from the repository root::

    PYTHONPATH=src python docs/make_screenshots.py [--out DIR]

(needs pinocchio, example-robot-data, the npm package ``three`` (``npm ci``) and
``/usr/bin/chromium``).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import torquemin as tm
from torquemin.viz.page3d import write_scenario_page
from torquemin.viz.pagecheck import canvas_content, problems, render

HERE = Path(__file__).resolve().parent
METHODS = ("mtn", "mtnd", "mbp", "mbpbr")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None,
                        help="folder for the page (default: a temporary one)")
    parser.add_argument("--png", type=Path, default=HERE / "img" / "panda_3d.png")
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="torquemin-docs-"))
    scenario = tm.load_scenario("panda_line")
    results = [tm.simulate(scenario.problem(), tm.make_method(m), hold=0.0,
                           meta={"scenario": scenario.name}) for m in METHODS]
    page = write_scenario_page(out, scenario.name, results, scenario.robot)
    seen = render(page, fragment="t=0.97&run=0&paused", screenshot=args.png)
    wrong = problems(seen, webgl=True, screenshot=args.png)
    if wrong:
        print("the page does not pass the browser check:\n  " + "\n  ".join(wrong),
              file=sys.stderr)
        return 1
    colours, share = canvas_content(args.png)
    size = page.stat().st_size
    print(f"{page}: {size / 1e6:.2f} MB ({size} bytes), {len(results)} methods over "
          f"{max(r.t[-1] for r in results):.2f} s at 30 frames/s")
    print(f"{args.png}: canvas {colours} colours, {100 * share:.0f} % of pixels drawn")
    return 0


if __name__ == "__main__":
    sys.exit(main())
