"""The user guide's Python examples run as written (on the built-in Marschner–Lobb volume where a
page uses ``vol``), so the docs cannot drift from the API."""

import pathlib
import re

import pytest

import raysplit as rs

DOCS = pathlib.Path(__file__).resolve().parents[2] / "docs"


def python_blocks(page):
    return re.findall(r"```python\n(.*?)```", (DOCS / page).read_text(encoding="utf-8"), re.S)


@pytest.mark.parametrize("page", ["guide/transfer-functions.md", "guide/cameras.md"])
def test_guide_examples_run(page):
    blocks = python_blocks(page)
    assert blocks, f"{page} has no Python example"
    namespace = {"rs": rs, "vol": rs.marschner_lobb(16)}
    for block in blocks:
        exec(compile(block, f"{page}", "exec"), namespace)


def test_every_guide_page_is_in_the_site_navigation():
    nav = (DOCS.parent / "mkdocs.yml").read_text(encoding="utf-8")
    for page in sorted((DOCS / "guide").glob("*.md")):
        assert f"guide/{page.name}" in nav, f"{page.name} is not in mkdocs.yml's nav"
