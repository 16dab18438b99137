"""The main job's report.html: well-formed, every image it references exists, it lists the table, the
command line and the versions; ``bmdp-mc report OUT`` rewrites it; it renders in headless Chromium
where one is installed."""

from __future__ import annotations

import json
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import pytest

pytest.importorskip("matplotlib")

from bmdp_mc.cli import main  # noqa: E402
from bmdp_mc.experiment import run_main_job  # noqa: E402

CORRIDOR = "models/workspaces/corridor.json"
SPECS = {"reach": "F goal", "twice": "F (goal & X F !goal)"}
#: Elements without an end tag in HTML.
VOID = {"meta", "img", "br", "hr", "link", "input"}


class _Page(HTMLParser):
    """Checks nesting (every element closed in order) and collects images, table rows and text."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.images: list[dict[str, str]] = []
        self.rows = 0
        self.text: list[str] = []
        self.errors: list[str] = []
        self.doctype = False

    def handle_decl(self, decl: str) -> None:
        self.doctype = decl.lower() == "doctype html"

    def handle_starttag(self, tag, attrs):
        if tag == "img":
            self.images.append(dict(attrs))
        if tag == "tr":
            self.rows += 1
        if tag not in VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes {self.stack[-1] if self.stack else 'nothing'}")
        else:
            self.stack.pop()

    def handle_data(self, data):
        self.text.append(data)


def parse(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    page.close()
    assert page.doctype and not page.errors and not page.stack, (page.errors, page.stack)
    return page


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    run_main_job(CORRIDOR, out=out, runs=4, seed=0, density=200, triangles=40, jobs=1, specs=SPECS,
                 command=["bmdp-mc", "run", "--workspace", CORRIDOR, "--runs", "4"])
    return out


def test_report_is_well_formed_and_its_images_exist(out):
    page = parse(out / "report.html")
    results = json.loads((out / "results.json").read_text())
    sources = [img["src"] for img in page.images]
    assert len(sources) == 3 * len(SPECS) and all(img.get("alt") for img in page.images)
    for src in sources:
        assert "/" not in src and (out / src).is_file()  # beside the page: the folder moves as one
        assert (out / src).read_bytes()[:4] == b"\x89PNG"
    expected = {f for row in results["rows"] for f in row["figures"].values()}
    assert set(sources) == expected
    text = " ".join(page.text)
    assert "bmdp-mc run --workspace models/workspaces/corridor.json --runs 4" in text
    for name in ("python", "numpy", "bmdp_mc"):
        assert name in text
    for name, formula in SPECS.items():
        assert name in text and formula in text
    assert "[" in text and "success rate" in text
    page_text = (out / "report.html").read_text()
    assert "http://" not in page_text and "https://" not in page_text and "<script" not in page_text


def test_report_command_rewrites_the_same_page(out, tmp_path, capsys):
    before = (out / "report.html").read_text()
    (out / "report.html").unlink()
    assert main(["report", str(out)]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {out / 'report.html'}"
    assert (out / "report.html").read_text() == before


def test_report_errors_are_one_line(out, tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "results.json" in err and len(err.strip().splitlines()) == 1
    broken = tmp_path / "broken"
    shutil.copytree(out, broken, ignore=shutil.ignore_patterns("cache"))
    (broken / "reach_route.png").unlink()
    assert main(["report", str(broken)]) == 2
    err = capsys.readouterr().err
    assert "reach_route.png" in err and "missing" in err
    (broken / "results.json").write_text("{not json")
    assert main(["report", str(broken)]) == 2
    assert "results.json" in capsys.readouterr().err


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        if shutil.which(name):
            return shutil.which(name)
    return None


@pytest.mark.skipif(_chromium() is None, reason="headless Chromium is not installed")
def test_report_renders_in_headless_chromium(out, tmp_path):
    import matplotlib.image as mpimg

    def coloured_pixels(page: Path) -> float:
        shot = tmp_path / f"{page.parent.name}.png"
        subprocess.run([_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                        "--window-size=1100,2400", f"--screenshot={shot}", page.as_uri()],
                       capture_output=True, timeout=120, cwd=tmp_path)
        assert shot.is_file()
        pixels = mpimg.imread(shot)[..., :3]
        return float((pixels.max(axis=-1) - pixels.min(axis=-1) > 0.25).mean())  # the page itself is grey

    # the same page without its images: colour comes from the figures being loaded and drawn
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy(out / "report.html", bare / "report.html")
    assert coloured_pixels(bare / "report.html") < 0.001  # a broken-image icon at most
    assert coloured_pixels(out / "report.html") > 0.01
