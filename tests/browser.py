"""The report as a browser lays it out: headless Chromium (Debian's ``chromium``).

:func:`measure` loads a copy of a report with a small script that, once laid out at the
given width, records what a reader would notice: whether the page scrolls sideways, which
elements stick out of the page (outside a box that scrolls on its own), which boxes
scroll on their own, and the smallest
text on screen, HTML and figure text alike (an SVG text's size is its font size times the
figure's scale on screen). Chromium prints the resulting DOM; the numbers are read back.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

CHROMIUM = next((p for p in (shutil.which("chromium"), shutil.which("chromium-browser")) if p), None)

_SCRIPT = """
<script>
window.addEventListener("load", () => {
  const root = document.documentElement;
  const width = root.clientWidth;
  const scrolls = (el) => {
    for (let p = el.parentElement; p; p = p.parentElement) {
      const s = getComputedStyle(p);
      if ((s.overflowX === "auto" || s.overflowX === "scroll") && p.scrollWidth > p.clientWidth - 1) return true;
    }
    return false;
  };
  const out = {width: width, page: root.scrollWidth, outside: [], smallest: 1e9, smallest_at: ""};
  for (const el of document.body.querySelectorAll("*")) {
    const r = el.getBoundingClientRect();
    if (r.width === 0 && r.height === 0) continue;
    if ((r.right > width + 1 || r.left < -1) && !scrolls(el) && !(el instanceof SVGElement && el.tagName !== "svg")) {
      out.outside.push(el.tagName.toLowerCase() + (el.id ? "#" + el.id : "") + " " + Math.round(r.right));
    }
  }
  out.scrolling = [];
  for (const box of document.body.querySelectorAll(".wide, .fig")) {
    const name = (box.querySelector("caption") || box).textContent.trim().slice(0, 40);
    if (box.scrollWidth > box.clientWidth + 1) out.scrolling.push(name);
  }
  const texts = document.body.querySelectorAll("p, li, td, th, caption, figcaption, h1, h2, h3, code, text");
  for (const el of texts) {
    if (!el.textContent.trim()) continue;
    const r = el.getBoundingClientRect();
    if (r.width === 0 && r.height === 0) continue;
    let size = parseFloat(getComputedStyle(el).fontSize);
    if (el instanceof SVGElement) {
      const m = el.getScreenCTM();
      size *= Math.sqrt(m.a * m.a + m.b * m.b);
    }
    if (size < out.smallest) {
      out.smallest = size;
      out.smallest_at = el.tagName + ": " + el.textContent.trim().slice(0, 40);
    }
  }
  const host = window.parent !== window ? window.parent.document.body : document.body;
  host.setAttribute("data-measure", JSON.stringify(out));
});
</script>
"""


def measure(report: Path, width: int, workdir: Path) -> dict:
    """Layout figures of ``report`` at ``width`` CSS pixels (a copy in ``workdir`` is loaded).

    Headless Chromium's window is at least 500 px wide, so the report is laid out in an
    iframe of ``width`` (a phone's viewport: its media queries apply)."""
    html = report.read_text(encoding="utf-8").replace("</body>", _SCRIPT + "</body>", 1)
    page = workdir / f"measured-{width}.html"
    page.write_text(html, encoding="utf-8")
    frame = workdir / f"frame-{width}.html"
    frame.write_text(
        f'<!DOCTYPE html><html><body style="margin:0"><iframe src="{page.name}" '
        f'style="width:{width}px;height:900px;border:0"></iframe></body></html>',
        encoding="utf-8",
    )
    command = [
        CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--allow-file-access-from-files",
        # no network: a closed machine refuses Chromium's background connections
        "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", f"--user-data-dir={workdir / 'chromium-profile'}",
        f"--window-size={max(width, 500) + 20},1000", "--virtual-time-budget=10000", "--dump-dom", frame.as_uri(),
    ]  # fmt: skip
    dom = subprocess.run(command, capture_output=True, text=True, timeout=120, check=True).stdout
    start = dom.index('data-measure="') + len('data-measure="')
    value = dom[start : dom.index('"', start)]
    return json.loads(value.replace("&quot;", '"').replace("&amp;", "&").replace("&lt;", "<").replace("&gt;", ">"))


def words_outside_margins(pdf: Path, margin_mm: tuple[float, float]) -> list[str]:
    """Words of ``pdf`` (poppler's ``pdftotext -bbox``) whose box leaves the page's text
    area, ``margin_mm`` (left, right) in from either edge: ``page: word``, one per word."""
    import re

    out = subprocess.run(["pdftotext", "-bbox", str(pdf), "-"], capture_output=True, text=True, check=True).stdout
    left, right = (m * 72 / 25.4 for m in margin_mm)
    outside = []
    for number, (width, body) in enumerate(
        re.findall(r'<page width="([\d.]+)" height="[\d.]+">(.*?)</page>', out, re.S)
    ):
        for x_min, x_max, word in re.findall(
            r'<word xMin="([\d.]+)" yMin="[\d.]+" xMax="([\d.]+)" yMax="[\d.]+">(.*?)</word>', body
        ):
            if float(x_min) < left - 1 or float(x_max) > float(width) - right + 1:
                outside.append(f"{number + 1}: {word}")
    return outside
