"""The report: every file the page names exists, the page parses, and a browser loads it all."""

from __future__ import annotations

import html.parser
import shutil
import subprocess
from pathlib import Path

import pytest

from safediff.planning import PlannerConfig
from safediff.reproduce.config import ReproduceConfig
from safediff.reproduce.driver import reproduce

CONFIG = PlannerConfig(batch=2, warm_start=2, trace=False)  # untraced: tracing costs more than these short episodes
BROWSER = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


class References(html.parser.HTMLParser):
    """Collects the files a page loads or links to, and fails on a tag closed out of order."""

    VOID = {"meta", "img", "br", "hr", "link", "input", "source"}

    def __init__(self):
        super().__init__()
        self.files, self.media, self.open = [], [], []

    def handle_starttag(self, tag, attrs):
        attributes = dict(attrs)
        for name in ("src", "href"):
            if name in attributes:
                self.files.append(attributes[name])
        if tag in ("img", "video"):
            self.media.append(attributes["src"])
        if tag not in self.VOID:
            self.open.append(tag)

    def handle_endtag(self, tag):
        assert self.open and self.open.pop() == tag, f"</{tag}> closes nothing open"


@pytest.fixture(scope="module")
def report(smoke_models, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("reproduce")
    config = ReproduceConfig(
        "test",
        episodes=1,
        sweep_episodes=1,
        robots=("point_mass",),
        trajectories=("states",),
        scales=(100,),
        batches=(2,),
        safety_methods=("diffuser", "projection"),
        max_steps=6,
    )
    reproduce(config, out, smoke_models["states"].diffusion_path.parent.parent, CONFIG, progress=False)
    return out / "index.html"


def _parse(page: Path) -> References:
    references = References()
    references.feed(page.read_text())
    references.close()
    assert not references.open, f"unclosed tags {references.open}"
    return references


def test_every_file_the_page_names_exists(report):
    references = _parse(report)
    assert len(references.media) == 2 + 2  # Fig. 2, Fig. 1, a video per method
    assert sum(name.endswith(".json") for name in references.files) == len(
        list((report.parent / "runs").glob("*.json"))
    )
    for name in references.files:
        assert not name.startswith(("http:", "https:", "/")), f"{name}: the page must work offline, from its folder"
        assert (report.parent / name).is_file(), name
    page = report.read_text()
    assert "<th>success [95 % CI]</th>" in page and "| point_mass |" not in page  # tables as HTML, not markdown


def _loaded(page: Path) -> str:
    """What the page's own check says after a headless browser has loaded it."""
    result = subprocess.run(
        [
            BROWSER,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--virtual-time-budget=15000",
            "--dump-dom",
            page.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    return next(line for line in result.stdout.splitlines() if line.startswith('<p id="media-check"'))


@pytest.mark.skipif(BROWSER is None, reason="no headless browser (Debian: apt-get install chromium)")
def test_a_browser_loads_every_image_and_video(report, tmp_path):
    assert "all 4 images and videos loaded" in _loaded(report)
    copy = tmp_path / "copy"
    shutil.copytree(report.parent, copy)
    (video,) = [p for p in (copy / "videos").iterdir() if "-projection-" in p.name]
    video.unlink()
    assert f"did not load: videos/{video.name}" in _loaded(copy / "index.html")  # the check can fail
