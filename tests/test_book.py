"""The rendered book: every chapter has its page, with its figures, and the screenshot."""
import re
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HTML = ROOT / "book" / "_build" / "html"
CHAPTERS = sorted(p.stem for p in (ROOT / "notebooks").glob("*.md"))
# chapters that draw figures; the last two print tables
WITH_FIGURES = [c for c in CHAPTERS if c[:2] not in ("09", "10")]

pytestmark = pytest.mark.skipif(not (HTML / "index.html").is_file(),
                                reason="the book is not built (make book builds it)")


def test_eleven_chapters_in_the_toc():
    toc = (ROOT / "book" / "_toc.yml").read_text()
    assert len(CHAPTERS) == 11 and all(f"notebooks/{c}" in toc for c in CHAPTERS)


@pytest.mark.parametrize("chapter", CHAPTERS)
def test_every_chapter_has_its_page(chapter):
    page = HTML / "notebooks" / f"{chapter}.html"
    assert page.is_file()
    html = page.read_text()
    assert "Traceback" not in html
    if chapter in WITH_FIGURES:
        images = re.findall(r'<img[^>]+src="([^"]+)"', html)
        assert images, f"{chapter} has no figure"
        for src in images:
            if not src.startswith("data:"):
                assert (page.parent / src).resolve().is_file(), src


def test_math_renders_offline():
    html = (HTML / "notebooks" / "05-verified-roas.html").read_text()
    assert "mathjax" in html.lower() and "cdn.jsdelivr" not in html


@pytest.mark.skipif(not (shutil.which("chromium") or shutil.which("chromium-browser")), reason="no chromium installed")
def test_screenshot_of_the_van_der_pol_page():
    shot = HTML / "van-der-pol.png"
    assert shot.is_file() and shot.stat().st_size > 50_000


def _cited_keys():
    text = " ".join(p.read_text() for p in (ROOT / "notebooks").glob("*.md"))
    return {k.strip() for group in re.findall(r"\{cite\}`([^`]+)`", text) for k in group.split(",")}


def test_every_cited_key_is_in_the_bibliography_and_the_paper():
    bib = (ROOT / "book" / "references.bib").read_text()
    entries = set(re.findall(r"@\w+\{([^,]+),", bib))
    paper = ROOT.parent / "shared" / "paper" / "paper.tex"
    cited = _cited_keys()
    assert cited and cited <= entries
    if paper.is_file():  # the keys are the paper's own
        tex_keys = {k.strip() for g in re.findall(r"\\cite\{([^}]+)\}", paper.read_text()) for k in g.split(",")}
        assert entries <= tex_keys


def test_references_page_lists_the_cited_entries():
    html = (HTML / "references.html").read_text()
    assert "dreal: an smt solver" in html.lower() and "Zubov" in html
    assert len(re.findall(r'class="citation"|role="doc-biblioentry"|<dt class="label"', html)) >= len(_cited_keys())


def test_chapters_link_their_citations_to_the_references_page():
    html = (HTML / "notebooks" / "05-verified-roas.html").read_text()
    assert html.count('href="../references.html#') >= 4


def test_a_killed_runs_staged_notebook_is_removed_and_never_rendered(tmp_path):
    """A run killed by a signal leaves its staged .NAME.tmp.ipynb behind: the next run removes
    it, and the book's configuration excludes such files (one broke a build with
    --warningiserror)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("run_notebooks", ROOT / "tools" / "run_notebooks.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    (tmp_path / ".01-safe-doa.tmp.ipynb").write_text("{}")
    (tmp_path / "01-safe-doa.ipynb").write_text("{}")  # a finished page stays
    assert mod.run([], "quick", {}, out=tmp_path) == {}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["01-safe-doa.ipynb"]
    assert '"**/.*.ipynb"' in (ROOT / "_config.yml").read_text()
