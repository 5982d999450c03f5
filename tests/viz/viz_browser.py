"""Headless Chromium driven by its own command line, for the report tests.

``open_page`` loads a copy of the page with a probe script appended that, once the page has
loaded, writes one JSON record into the DOM: for every ``<img>`` whether it decoded, its size,
its place on the page and the pixel variance of its decoded pixels (drawn onto a canvas), plus
the page's height. ``--dump-dom`` returns the DOM after load, ``--enable-logging=stderr`` the
console messages (a ``CONSOLE`` line per message), ``--screenshot`` a PNG of the page.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
ENSURE = ROOT / "scripts" / "ensure-chromium.sh"
FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--hide-scrollbars", "--enable-logging=stderr", "--v=0", "--virtual-time-budget=10000",
)  # fmt: skip
PROBE = """<script id="hcce-probe-script">
window.addEventListener("load", () => {
  const images = [];
  for (const im of document.images) {
    const r = im.getBoundingClientRect();
    const rec = {alt: im.alt, ok: im.complete && im.naturalWidth > 0, width: im.naturalWidth,
                 height: im.naturalHeight, left: r.left + window.scrollX,
                 top: r.top + window.scrollY, shown_width: r.width, shown_height: r.height,
                 variance: null};
    if (rec.ok) {
      const c = document.createElement("canvas");
      c.width = im.naturalWidth; c.height = im.naturalHeight;
      const g = c.getContext("2d");
      g.drawImage(im, 0, 0);
      const d = g.getImageData(0, 0, c.width, c.height).data;
      let s = 0, s2 = 0, n = 0;
      for (let i = 0; i < d.length; i += 4) {
        const y = 0.299 * d[i] + 0.587 * d[i + 1] + 0.114 * d[i + 2];
        s += y; s2 += y * y; n += 1;
      }
      rec.variance = s2 / n - (s / n) * (s / n);
    }
    images.push(rec);
  }
  const out = document.createElement("pre");
  out.id = "hcce-probe";
  out.textContent = JSON.stringify({images: images,
                                    height: document.documentElement.scrollHeight});
  document.body.appendChild(out);
});
</script>"""


@dataclass
class Page:
    dom: str
    console: list[str]  # console messages of the page
    images: list[dict]
    height: int


def chromium() -> str | None:
    """The browser's path, installing it first (scripts/ensure-chromium.sh) where missing."""
    found = shutil.which("chromium") or (
        "/usr/bin/chromium" if os.path.exists("/usr/bin/chromium") else None
    )
    if found is None and ENSURE.exists():
        subprocess.run(["sh", str(ENSURE)], check=False, timeout=900)
        found = shutil.which("chromium") or (
            "/usr/bin/chromium" if os.path.exists("/usr/bin/chromium") else None
        )
    return found


def _run(browser: str, args: list[str], profile: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [browser, *FLAGS, f"--user-data-dir={profile}", *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def console_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if re.search(r":CONSOLE[:(]", line)]


def open_page(browser: str, html_file: Path, work: Path) -> Page:
    """Load ``html_file`` (a probed copy of it) and read what the page did."""
    text = html_file.read_text(encoding="utf-8")
    probed = work / f"probed-{html_file.name}"
    probed.write_text(text.replace("</body>", PROBE + "</body>"), encoding="utf-8")
    plain = _run(browser, ["--dump-dom", html_file.resolve().as_uri()], work / "profile-a")
    run = _run(browser, ["--dump-dom", probed.resolve().as_uri()], work / "profile-b")
    if run.returncode != 0 or plain.returncode != 0:
        raise RuntimeError(f"chromium failed: {run.stderr[-2000:]}{plain.stderr[-2000:]}")
    found = re.search(r'<pre id="hcce-probe">(.*?)</pre>', run.stdout, re.S)
    if found is None:
        raise RuntimeError("the probe did not run (the page never finished loading)")
    record = json.loads(found.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    return Page(plain.stdout, console_lines(plain.stderr), record["images"], record["height"])


def screenshot(browser: str, html_file: Path, work: Path, width: int, height: int) -> np.ndarray:
    """The page as an RGB array ``[height, width, 3]``."""
    from PIL import Image

    shot = work / f"{html_file.stem}.png"
    run = _run(
        browser,
        [f"--screenshot={shot}", f"--window-size={width},{height}", html_file.resolve().as_uri()],
        work / "profile-c",
    )
    if run.returncode != 0 or not shot.exists():
        raise RuntimeError(f"chromium screenshot failed: {run.stderr[-2000:]}")
    with Image.open(shot) as im:
        return np.asarray(im.convert("RGB"))
