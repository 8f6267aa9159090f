"""`<out>/index.html`: a reproduction on one page, offline (no script, style or font from
elsewhere): the settings, Table III, the safety table, the figures, and one rollout video per
robot and method, next to links to every cell's JSON and to the videos of its failures.

The page checks itself in the browser: a short inline script waits for every image and video
and writes what failed to load into the banner at the top (`#media-check`), so a folder that
was copied without its videos says so instead of showing empty boxes.
"""

from __future__ import annotations

import html
from dataclasses import dataclass
from pathlib import Path

from envs.files import write_atomically

MEDIA_CHECK = """
<script>
window.addEventListener("load", () => {
  const media = [...document.querySelectorAll("img, video")];
  const loaded = (element) => element.tagName === "IMG"
    ? Promise.resolve(element.complete && element.naturalWidth > 0)
    : new Promise((done) => {
        if (element.readyState >= 2) return done(true);
        element.addEventListener("loadeddata", () => done(true), { once: true });
        element.addEventListener("error", () => done(false), { once: true });
        setTimeout(() => done(element.readyState >= 2), 5000);
      });
  Promise.all(media.map(loaded)).then((results) => {
    const missing = media.filter((_, i) => !results[i]).map((element) => element.getAttribute("src"));
    const banner = document.getElementById("media-check");
    banner.textContent = missing.length
      ? "did not load: " + missing.join(", ")
      : "all " + media.length + " images and videos loaded";
    banner.className = missing.length ? "missing" : "ok";
  });
});
</script>
"""

STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f0f0f0; }
td:first-child, td:nth-child(2), td:nth-child(3) { text-align: left; }
img { max-width: 100%; }
.videos { display: grid; grid-template-columns: repeat(auto-fill, minmax(280px, 1fr)); gap: 1em; }
figure { margin: 0; } video { width: 100%; }
#media-check.missing { background: #fdd; padding: 0.5em; } #media-check.ok { color: #070; }
"""


@dataclass(frozen=True)
class Video:
    path: Path
    caption: str


def markdown_table(text: str) -> str:
    """Our tables' markdown (`safediff.reproduce.tables`: lines of prose, then one pipe table) as HTML."""
    parts, rows = [], []
    for line in text.splitlines():
        if line.startswith("|"):
            cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
            if not all(set(cell) <= {"-"} for cell in cells):  # the header's separator line
                rows.append(cells)
        elif line.strip():
            parts.append(f"<p>{html.escape(line)}</p>")
    if rows:
        header, *body = rows
        parts.append(
            "<table><thead><tr>"
            + "".join(f"<th>{html.escape(cell)}</th>" for cell in header)
            + "</tr></thead><tbody>"
            + "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in body)
            + "</tbody></table>"
        )
    return "\n".join(parts)


def write(
    out: Path,
    settings: str,
    tables: dict[str, Path],
    figures: dict[str, Path],
    videos: list[Video],
    cells: dict[Path, list[Video]],
) -> Path:
    """The page at `out/index.html`; every path is written relative to `out`. `cells`: every cell's
    file, with the videos of its failures (linked, not shown: there are many)."""

    def link(path: Path) -> str:
        return html.escape(path.relative_to(out).as_posix(), quote=True)

    sections = [
        "<h1>safediff reproduce</h1>\n<p id='media-check'>checking images and videos...</p>",
        f"<p>{html.escape(settings)}</p>",
    ]
    for title, path in tables.items():
        sections.append(f"<h2>{html.escape(title)}</h2>\n<p><a href='{link(path)}'>{link(path)}</a></p>\n")
        sections.append(markdown_table(path.read_text()))
    for title, path in figures.items():
        sections.append(
            f"<h2>{html.escape(title)}</h2>\n<img src='{link(path)}' alt='{html.escape(title, quote=True)}'>"
        )
    if videos:
        sections.append("<h2>Rollouts</h2>\n<div class='videos'>")
        sections.extend(
            f"<figure><video src='{link(v.path)}' controls muted loop preload='auto'></video>"
            f"<figcaption>{html.escape(v.caption)}</figcaption></figure>"
            for v in videos
        )
        sections.append("</div>")

    def failures(found: list[Video]) -> str:
        listed = ", ".join(f"<a href='{link(v.path)}'>{html.escape(v.caption)}</a>" for v in found)
        return f"; failures: {listed}" if found else ""

    sections.append(
        "<h2>Cells</h2>\n<p>One JSON per evaluated configuration, with everything that produced it, and a "
        "video of the first episode of each way its episodes failed.</p>\n<ul>"
        + "".join(
            f"<li><a href='{link(path)}'>{html.escape(path.name)}</a>{failures(found)}</li>"
            for path, found in cells.items()
        )
        + "</ul>"
    )
    page = (
        "<!doctype html>\n<html lang='en'>\n<head><meta charset='utf-8'><title>safediff reproduce</title>"
        f"<style>{STYLE}</style></head>\n<body>\n" + "\n".join(sections) + MEDIA_CHECK + "</body>\n</html>\n"
    )
    return write_atomically(out / "index.html", lambda partial: partial.write_text(page))
