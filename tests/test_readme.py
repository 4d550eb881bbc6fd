"""The README and docs/: generated tables refreshed together from the stages' outputs, links that resolve, and a
README that stays a front page."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest
import yaml

from pipeline.readme import BLOCK, documents, refresh, update_readme
from tests.conftest import ROOT

DOCS = documents(ROOT / "README.md")
LINK = re.compile(r"\]\((?P<target>[^)\s]+)\)")


def _prose(path) -> str:
    """A document's text without its generated blocks' bodies (the stages write those)."""
    return BLOCK.sub(lambda m: m.group(1) + m.group(4), path.read_text())


def _slug(heading: str) -> str:
    """GitHub's anchor for a markdown heading."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_the_readme_refreshes_with_every_doc_beside_it():
    assert DOCS[0] == ROOT / "README.md" and len(DOCS) > 5
    assert {p.name for p in DOCS} >= {"model.md", "policy.md", "evaluation.md", "deployment.md", "can.md",
                                      "guarantees.md", "results.md", "profiles.md"}


def test_every_generated_table_comes_from_a_stage_output():
    """Every generated block of the README and docs names a file under a ``dvc.yaml`` stage output, and the
    results people read (the model's validation, the policy's checks, the evaluation's tables) are generated."""
    outs = [o if isinstance(o, str) else next(iter(o))
            for st in yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"].values() for o in st["outs"]]
    sources = [m["src"] for doc in DOCS for m in BLOCK.finditer(doc.read_text())]
    for src in sources:
        assert any(src.startswith(o.replace("${collect.campaign}", "") + "/") for o in outs), src
    results = {m["src"] for m in BLOCK.finditer((ROOT / "docs" / "results.md").read_text())}
    assert {"data/dynamics/validation.md", "data/policy/checks.md", "data/eval/in_distribution.md",
            "data/eval/out_of_distribution.md", "data/eval/promotion.md"} <= results


def test_links_and_anchors_resolve():
    for doc in DOCS:
        for m in LINK.finditer(_prose(doc)):
            target = m["target"]
            if target.startswith(("http://", "https://")) or target.endswith(".png"):
                continue  # the web; figures that `make docs` / `make screenshots` draw
            path, _, anchor = target.partition("#")
            dest = (doc.parent / path).resolve() if path else doc
            assert dest.exists(), f"{doc.name}: link to {target}: no such file"
            if anchor and dest.suffix == ".md":
                slugs = {_slug(h) for h in re.findall(r"^#+ (.+)$", dest.read_text(), re.M)}
                assert anchor in slugs, f"{doc.name}: link to {target}: no such heading"


def test_the_readme_is_a_front_page_and_no_page_cites_a_tracker():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 120
    status = readme[: readme.index("\n## ")]  # before the first section: what it is, and how well it works
    assert "not a controller to deploy" in status and "challenger" in status
    for cmd in ("make repro", "make test", "make repro PROFILE=tiny", "make ui", "reinvbc simulate",
                "reinvbc report", "reinvbc pull", "reinvbc sil"):
        assert cmd in readme, cmd
    for doc in DOCS:
        prose = _prose(doc)
        assert not re.search(r"\bissues? \d+|the policy issue|\(issue", prose, re.I), doc.name
        assert "session" not in prose, doc.name


def test_refresh_fills_the_readme_and_the_docs_together_or_not_at_all(tmp_path, capsys):
    (tmp_path / "docs").mkdir()
    (tmp_path / "a.md").write_text("| a |\n")
    readme, doc = tmp_path / "README.md", tmp_path / "docs" / "results.md"
    readme.write_text("intro, no tables\n")
    block = "<!-- generated:{} -->\n{}<!-- /generated -->\n"
    doc.write_text("x\n" + block.format("a.md", "old\n") + "y\n" + block.format("b.md", ""))
    before = doc.read_text()
    with pytest.raises(FileNotFoundError, match=r"docs/results.md shows b.md, which does not exist"):
        refresh(documents(readme), tmp_path)
    assert doc.read_text() == before  # a.md was not spliced in either
    (tmp_path / "b.md").write_text("| b |\n")
    assert update_readme(readme, tmp_path) == ["a.md", "b.md"]
    assert doc.read_text() == "x\n" + block.format("a.md", "| a |\n") + "y\n" + block.format("b.md", "| b |\n")
    assert readme.read_text() == "intro, no tables\n"
    res = subprocess.run([sys.executable, "-m", "pipeline.cli", "readme", "--readme", str(readme), "--root",
                          str(tmp_path)], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0 and res.stdout.splitlines() == [f"{doc}: refreshed a.md", f"{doc}: refreshed b.md"]
    doc.write_text("no blocks\n")
    with pytest.raises(ValueError, match="no <!-- generated:FILE --> blocks"):
        update_readme(readme, tmp_path)
