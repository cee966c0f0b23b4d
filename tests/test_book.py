"""The rendered book: every chapter has its page, with its figures, and the screenshot."""
import re
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HTML = ROOT / "book" / "_build" / "html"
CHAPTERS = sorted(p.stem for p in (ROOT / "notebooks").glob("*.md"))
# chapters that draw figures (12, 13 and 14 show tables; 15 to 17 are the user guide, 18 the methods)
WITH_FIGURES = [c for c in CHAPTERS if c[:2] not in ("12", "13", "14", "18") and "guide" not in c]

pytestmark = pytest.mark.skipif(not (HTML / "index.html").is_file(),
                                reason="the book is not built (make book builds it)")


def test_every_chapter_and_guide_page_in_the_toc():
    toc = (ROOT / "book" / "_toc.yml").read_text()
    assert len(CHAPTERS) == 19 and all(f"notebooks/{c}" in toc for c in CHAPTERS)
    assert toc.index("User guide") < toc.index("notebooks/15-guide") < toc.index("notebooks/17-guide")


def test_results_page_is_linked_and_has_a_row_per_example():
    assert 'href="notebooks/14-results.html"' in (HTML / "index.html").read_text()
    html = (HTML / "notebooks" / "14-results.html").read_text()
    assert all(name in html for name in ("van_der_pol", "two_machine", "power_4d"))


@pytest.mark.parametrize("chapter", ["06-van-der-pol", "07-two-machine", "08-power-4d"])
def test_example_chapters_link_their_certificate_and_figure(chapter):
    html = (HTML / "notebooks" / f"{chapter}.html").read_text()
    links = re.findall(r'<a href="\.\./([^"]+\.(?:json|png))" download>', html)
    assert {Path(l).suffix for l in links} == {".json", ".png"}
    assert all((HTML / l).is_file() for l in links)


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
@pytest.mark.parametrize("chapter", ["06-van-der-pol", "08-power-4d", "09-grown-region"])
def test_screenshots_of_the_example_and_growth_pages(chapter):
    shot = HTML / "screenshots" / f"{chapter}.png"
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


def run_notebooks():
    import importlib.util

    spec = importlib.util.spec_from_file_location("run_notebooks", ROOT / "tools" / "run_notebooks.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_chapters_run_after_the_chapters_they_read_from():
    """The build runs chapters side by side, each after those whose artifacts it reads: the
    names must be chapters, earlier in the book (the order they are submitted in)."""
    after = run_notebooks().AFTER
    assert set(after) <= set(CHAPTERS)
    assert all(set(deps) <= set(CHAPTERS) and all(d < c for d in deps) for c, deps in after.items())


def test_two_at_a_time_a_chapter_runs_after_those_it_reads_from(tmp_path):
    """On the local Dask cluster, "late" waits for "early" (it reads what early wrote) while
    "free" runs beside them; every page is written, none is left staged."""
    cell = "```{code-cell} ipython3\n%s\n```\n"
    text = (ROOT / "notebooks" / "14-results.md").read_text()
    head = text[:text.index("---", 3) + 4]  # a chapter's front matter: jupytext's format, the kernel
    params = cell % ":tags: [parameters]\n\nprofile = 'quick'"
    src = {"early": "import time; time.sleep(3); open('early.txt', 'w').write('made')",
           "late": "assert open('early.txt').read() == 'made'", "free": "print('free')"}
    for name, code in src.items():
        (tmp_path / f"{name}.md").write_text(head + params + cell % code)
    out = tmp_path / "out"
    times = run_notebooks().run([tmp_path / f"{n}.md" for n in src], "quick", {}, out=out, jobs=2,
                                after={"late": ["early"]})
    assert set(times) == set(src) and sorted(p.name for p in out.glob("*.ipynb")) == ["early.ipynb", "free.ipynb",
                                                                                    "late.ipynb"]


def test_a_killed_runs_staged_notebook_is_removed_and_never_rendered(tmp_path):
    """A run killed by a signal leaves its staged .NAME.tmp.ipynb behind: the next run removes
    it, and the book's configuration excludes such files (one broke a build with
    --warningiserror)."""
    mod = run_notebooks()
    (tmp_path / ".01-safe-doa.tmp.ipynb").write_text("{}")
    (tmp_path / "01-safe-doa.ipynb").write_text("{}")  # a finished page stays
    assert mod.run([], "quick", {}, out=tmp_path) == {}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["01-safe-doa.ipynb"]
    assert '"**/.*.ipynb"' in (ROOT / "_config.yml").read_text()


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# measured in the page itself, after its style sheets: elements wider than their box, tables,
# and images with neither a caption nor an alt text of their own (myst-nb's default alt is the
# image's file name)
PROBE = """<script>
(function () {
  const wide = [];
  document.querySelectorAll("div.cell_input, div.cell_input pre, div.cell_output, div.cell_output pre, "
                            + "div.cell_output div.output").forEach(function (e) {
    if (e.scrollWidth > e.clientWidth + 1) wide.push(e.className + " " + e.scrollWidth + ">" + e.clientWidth);
  });
  const bare = [].filter.call(document.querySelectorAll("div.cell_output img"), function (i) {
    return !i.closest("figure") && (!i.alt || /\\.(png|jpe?g|svg)$/.test(i.alt));
  }).length;
  const tables = document.querySelectorAll("div.cell_output table").length;
  const long = [];  // code and printed lines wider than the content column (80 characters)
  document.querySelectorAll("div.cell_input pre, div.cell_output pre").forEach(function (e) {
    e.textContent.split("\\n").forEach(function (l) { if (l.length > 80) long.push(l.slice(0, 70)); });
  });
  const pre = document.createElement("pre");
  pre.id = "safedoa-probe";
  pre.textContent = JSON.stringify({wide: wide, bare: bare, tables: tables, long: long});
  document.body.appendChild(pre);
})();
</script>"""


def _probe(page: Path) -> dict:
    import json
    import subprocess
    import tempfile

    probe = page.with_name(f".probe-{page.name}")
    probe.write_text(page.read_text().replace("</body>", PROBE + "</body>"))
    try:
        out = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                              "--no-first-run", "--disable-background-networking", "--disable-component-update",
                              "--disable-sync", f"--user-data-dir={tempfile.mkdtemp()}", "--window-size=1280,2000",
                              "--dump-dom", probe.as_uri()], capture_output=True, text=True, timeout=120).stdout
    finally:
        probe.unlink()
    import html as _html

    m = re.search(r'<pre id="safedoa-probe"[^>]*>(.*?)</pre>', out, re.S)
    assert m, f"the probe did not run on {page.name}"
    return json.loads(_html.unescape(m.group(1)))


@pytest.mark.skipif(not CHROMIUM, reason="no chromium installed")
@pytest.mark.parametrize("chapter", CHAPTERS)
def test_no_page_scrolls_sideways_and_no_line_is_over_80_characters(chapter):
    seen = _probe(HTML / "notebooks" / f"{chapter}.html")
    assert seen["wide"] == [], f"{chapter}: wider than the page: {seen['wide'][:5]}"
    assert seen["long"] == [], f"{chapter}: lines over 80 characters: {seen['long'][:5]}"
    if chapter[:2] in ("06", "07", "08", "12", "14"):  # results are HTML tables, not printed lines
        assert seen["tables"] >= 1
    assert seen["bare"] == 0, f"{chapter}: {seen['bare']} figures without a caption or an alt text"


@pytest.mark.skipif(not CHROMIUM, reason="no chromium installed")
def test_the_probe_sees_a_line_wider_than_the_page(tmp_path):
    page = tmp_path / "wide.html"
    page.write_text('<html><body><div class="cell_output" style="width: 600px; overflow: auto"><pre>'
                    + "x" * 400 + '</pre></div><div class="cell_output"><img src="a.png" alt="a.png"></div>'
                    + '<div class="cell_input"><pre>' + "y" * 80 + "\n" + "z" * 81 + '</pre></div></body></html>')
    seen = _probe(page)
    assert seen["wide"] and seen["bare"] == 1 and seen["tables"] == 0
    assert seen["long"] == ["x" * 70, "z" * 70]


def test_the_book_and_the_code_cite_nothing_outside_the_repository():
    """The proofs the code relies on are in the book (chapter 18), not in a file the
    repository does not have."""
    files = [*ROOT.glob("safedoa/**/*.py"), *ROOT.glob("notebooks/*.md"), ROOT / "README.md",
             *ROOT.glob("book/*.md"), *ROOT.glob("benchmarks/*.py"), *ROOT.glob("tools/*.py")]
    cited = [p.relative_to(ROOT).as_posix() for p in files if "DESIGN.md" in p.read_text()]
    assert cited == []
    methods = (ROOT / "notebooks" / "18-methods.md").read_text()
    for module in ("certificate", "grow", "reach", "lyapunov", "robust"):  # each cites its section
        section = re.search(r'chapter 18, "([^"]+)"', next(ROOT.glob(f"safedoa/*/{module}.py")).read_text())
        assert section and f"## {section[1]}" in methods, module
