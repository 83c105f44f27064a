"""The README as a user reads it: its Python (and that of docs/) runs as written, its quick start
is what CI runs.

The Python blocks are pasted in order into one script and run by a fresh interpreter in a fresh
temporary directory (not the repository), so they may rely on nothing but the installed package.
"""

import os
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
MAX_CHARS = 12_000
QUICK_START = [
    "bash scripts/install-system-deps.sh && pip install . && tiltbot run stepover --render --report",
    'bash scripts/install-system-deps.sh && pip install ".[test]" && python -m pytest -q',
]
# a fence line opens (```lang) or closes (```) a block
FENCE = re.compile(r"^```(\w*)\s*$")


def _text() -> str:
    return README.read_text(encoding="utf-8")


def code_blocks(text: str) -> list[tuple[str, str]]:
    """``(language, body)`` of every fenced block of ``text``, in order."""
    blocks, lang, body = [], None, []
    for line in text.splitlines():
        m = FENCE.match(line)
        if lang is None:
            if m:
                lang, body = m.group(1), []
        elif m and not m.group(1):
            blocks.append((lang, "\n".join(body) + "\n"))
            lang = None
        else:
            body.append(line)
    assert lang is None, "README.md has an unclosed code block"
    return blocks


def section(text: str, title: str) -> str:
    """The body of the ``## title`` section, up to the next ``## `` heading."""
    m = re.search(rf"^## {re.escape(title)}\s*$(.*?)(?=^## |\Z)", text, re.M | re.S)
    assert m, f"README.md has no '## {title}' section"
    return m.group(1)


def test_code_blocks_parser():
    text = "a\n```python\nx = 1\n```\n```bash\nls\n```\n"
    assert code_blocks(text) == [("python", "x = 1\n"), ("bash", "ls\n")]


def test_readme_is_short():
    n = len(_text())
    assert n <= MAX_CHARS, f"README.md has {n} characters, at most {MAX_CHARS}"


def test_quick_start_is_one_block_with_the_two_commands():
    blocks = code_blocks(section(_text(), "Quick start"))
    assert len(blocks) == 1, f"Quick start must have one code block, has {len(blocks)}"
    lang, body = blocks[0]
    assert lang == "bash"
    assert [line for line in body.splitlines() if line.strip()] == QUICK_START


def test_ci_runs_the_quick_start_test_command():
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert QUICK_START[1] in ci.splitlines()


def test_docs_links_exist():
    links = re.findall(r"\]\((docs/[^)#\s]+\.md)(?:#[^)]*)?\)", _text())
    assert links, "README.md links no docs/*.md page"
    missing = sorted({p for p in links if not (ROOT / p).is_file()})
    assert not missing, f"README.md links missing pages: {missing}"


def test_docs_pages_link_existing_pages():
    pages = sorted((ROOT / "docs").glob("*.md"))
    assert pages
    for page in pages:
        for target in re.findall(r"\]\(([^)#\s:]+\.md)(?:#[^)]*)?\)", page.read_text("utf-8")):
            assert (page.parent / target).is_file(), f"{page.name} links missing {target}"


def _run_blocks(text: str, tmp_path: pathlib.Path) -> subprocess.CompletedProcess:
    """Run the python blocks of ``text``, in order, as one script in a fresh directory."""
    blocks = [body for lang, body in code_blocks(text) if lang == "python"]
    assert blocks, "no python block"
    script = tmp_path / "blocks.py"
    script.write_text("\n".join(blocks), encoding="utf-8")
    work = tmp_path / "cwd"
    work.mkdir()
    return subprocess.run(
        [sys.executable, str(script)],
        cwd=work,
        env=dict(os.environ, MUJOCO_GL="egl"),
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.slow
def test_python_blocks_run_as_written(tmp_path):
    r = _run_blocks(_text(), tmp_path)
    assert r.returncode == 0, f"README's python failed (exit {r.returncode}):\n{r.stderr[-3000:]}"


DOC_PAGES_WITH_PYTHON = sorted(
    p.name for p in (ROOT / "docs").glob("*.md") if "```python" in p.read_text("utf-8")
)


@pytest.mark.slow
@pytest.mark.parametrize("name", DOC_PAGES_WITH_PYTHON)
def test_docs_python_blocks_run_as_written(name, tmp_path):
    r = _run_blocks((ROOT / "docs" / name).read_text("utf-8"), tmp_path)
    assert r.returncode == 0, f"{name}'s python failed (exit {r.returncode}):\n{r.stderr[-3000:]}"
