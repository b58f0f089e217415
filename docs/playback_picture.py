"""Write docs/playback.png: one picture of the default plan (scenario pr2-paper), framed on
the ring and the cylinder, rendered from the meshcat playback page by headless Chromium.

Run: PYTHONPATH=. python docs/playback_picture.py [--plan DIR] [--n N] [--step K]

Without ``--plan`` it first plans pr2-paper (``chompjax plan pr2-paper --no-html``, a few
minutes on a 2-core CPU; ``--n 100`` is faster but plans a different motion). The page is
:func:`chompjax.viz.export_html` at one animation frame (the camera looks at the cylinder
and the ring: :func:`chompjax.viz.framed_region`), the picture Chromium's screenshot of it.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np

from chompjax import viz

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "playback.png")
SIZE = (1024, 768)  # [px] window of the screenshot
BUDGET_MS = 10000  # Chromium's virtual time for the page to load and draw [ms]
MIN_CYLINDER = 0.04  # least share of the picture the cylinder must cover
MIN_RING_PX = 400  # least number of pixels in the ring's strain colour


def make_plan(folder: str, n: int | None) -> str:
    """Plan pr2-paper into ``folder`` with the ``chompjax`` command (``n`` waypoints per
    step, None: the scenario's 300); returns the folder."""
    cmd = [sys.executable, "-m", "chompjax.cli", "plan", "pr2-paper", "--out", folder,
           "--no-html"] + (["--n", str(n)] if n else [])
    subprocess.run(cmd, check=True)
    return folder


def pick_frame(pd: viz.PlaybackData, step: int | None) -> int:
    """Animation frame of the picture: the last frame of assembly step ``step`` (None: the
    step before the last, where the ring is stretched round the cylinder's side)."""
    steps = np.asarray(pd.steps)
    if step is None:
        step = max(int(steps.max()) - 1, int(steps.min()))
    frames = np.flatnonzero(steps == step)
    if len(frames) == 0:
        raise ValueError(f"the plan has no step {step} (steps {steps.min()}-{steps.max()})")
    return int(frames[-1])


def chromium() -> str:
    """Path of a Chromium binary (chromium, chromium-browser or google-chrome)."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    raise FileNotFoundError("no chromium on PATH (Debian: apt-get install chromium)")


def screenshot(html: str, png: str, tmp: str) -> None:
    """Render the page ``html`` to ``png`` (SIZE pixels) with headless Chromium."""
    cmd = [chromium(), "--headless", "--no-sandbox", "--disable-gpu",
           "--enable-unsafe-swiftshader", f"--user-data-dir={os.path.join(tmp, 'profile')}",
           f"--screenshot={png}", f"--window-size={SIZE[0]},{SIZE[1]}", "--hide-scrollbars",
           f"--virtual-time-budget={BUDGET_MS}", "file://" + os.path.abspath(html)]
    subprocess.run(cmd, capture_output=True, timeout=300, check=False)
    if not os.path.isfile(png):
        raise RuntimeError("chromium wrote no screenshot")


def check_picture(png: str, ring_rgb: tuple) -> tuple:
    """Share of the picture covered by the (teal) cylinder and the number of pixels in the
    ring's colour ``ring_rgb`` (0-1 floats); raises when either is too small to see."""
    from PIL import Image

    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    cylinder = float(np.mean((np.abs(g - b) < 25) & (g > r + 60)))
    want = np.round(255 * np.asarray(ring_rgb)).astype(int)
    ring = int(np.sum(np.all(np.abs(img - want) <= 12, axis=-1)))
    if cylinder < MIN_CYLINDER or ring < MIN_RING_PX:
        raise RuntimeError(f"cylinder {100 * cylinder:.1f} % of the picture, ring {ring} px: "
                           "too small")
    return cylinder, ring


def render(plan: str, out: str, step: int | None) -> str:
    """Write the picture of ``plan`` (a plan folder) at ``step`` to ``out``; returns it."""
    pd = viz.PlaybackData(plan)
    frame = pick_frame(pd, step)
    with tempfile.TemporaryDirectory() as tmp:
        html = viz.export_html(plan, os.path.join(tmp, "page.html"), frame=frame, play=False)
        png = os.path.join(tmp, "page.png")
        screenshot(html, png, tmp)
        cylinder, ring = check_picture(png, viz.strain_rgb(pd.strain[frame]))
        shutil.copyfile(png, out)
    print(f"wrote {out}: step {pd.steps[frame]}, frame {frame}, cylinder "
          f"{100 * cylinder:.1f} % of the picture, ring {ring} px")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--plan", help="an existing plan folder (default: plan pr2-paper now)")
    ap.add_argument("--n", type=int, default=None, help="waypoints per step when planning")
    ap.add_argument("--step", type=int, default=None,
                    help="assembly step shown, at its end (default: the one before the last)")
    ap.add_argument("--out", default=OUT)
    a = ap.parse_args(argv)
    if a.plan:
        render(a.plan, a.out, a.step)
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        render(make_plan(os.path.join(tmp, "plan"), a.n), a.out, a.step)
    return 0


if __name__ == "__main__":
    sys.exit(main())
