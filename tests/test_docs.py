"""Every documentation reference resolves: Markdown links, ``*.md`` mentions, module paths.

- Relative links ``[text](target)`` of the repository's Markdown pages lead to a file or
  folder of the repository (relative to the page; an ``#anchor`` is ignored).
- A ``*.md`` file named in those pages, or in a docstring or comment under ``irujax/``,
  ``train/``, ``eval/`` or ``kernels/``, exists: a name with a folder (``docs/metrics.md``)
  relative to the repository root or to the mentioning file, a bare name (``MODEL_CARD.md``)
  somewhere in the repository, unless it is a document of another project that the text names
  as such (``EXTERNAL_DOCUMENTS``). A reference to a document the repository lacks is one a
  reader cannot follow.
- The module paths that the architecture and contributor pages name (``irujax/fusion.py``,
  ``irujax/io/``, ``irujax.export.read_map``, ``irujax/mapping.py:write_outputs``) exist, down
  to the module-level name when one is given.

The checks read files as text (``ast`` for Python); nothing is imported.
"""

import ast
import io
import re
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

DOC_PAGES = ("README.md", "CONTRIBUTING.md", "BENCHMARKS.md", "RELIABILITY.md", "SCALING.md")
CODE_DIRS = ("irujax", "train", "eval", "kernels")
MODULE_PAGES = ("docs/architecture.md", "docs/formats.md", "docs/metrics.md", "CONTRIBUTING.md")
"""Pages whose module paths are checked down to the module-level name."""

EXTERNAL_DOCUMENTS = frozenset({
    # the Lanelet2 project's tagging specification, cited by irujax/export/osm.py
    "LinestringTagging.md",
    "LaneletAndAreaTagging.md",
})

_URL = re.compile(r"[a-z][a-z0-9+.-]*://\S+", re.IGNORECASE)
_LINK = re.compile(r"\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_MD = re.compile(r"(?<![\w./-])((?:[\w.-]+/)*[\w.-]*\w\.md)(?![\w<>/])")
_PATH = re.compile(r"(?<![\w./<>-])((?:irujax|kernels|train|eval|tests)/[\w/.-]*?)"
                   r"(?::(\w+))?(?![\w/<>.-]|\.\w)")
_DOTTED = re.compile(r"(?<![\w./-])((?:irujax|kernels|train|eval)(?:\.\w+)+)")


def markdown_pages(root: Path = ROOT) -> list[Path]:
    """The repository's Markdown pages: the top-level ones and ``docs/*.md``."""
    pages = [root / p for p in DOC_PAGES if (root / p).is_file()]
    return pages + sorted((root / "docs").glob("*.md"))


def python_files(root: Path = ROOT) -> list[Path]:
    """The Python files of the library, the kernels and the scripts."""
    return sorted(p for d in CODE_DIRS for p in (root / d).rglob("*.py"))


def prose_of_python(source: str) -> str:
    """The docstrings and comments of a Python source, one after the other."""
    parts = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            doc = ast.get_docstring(node, clean=False)
            if doc:
                parts.append(doc)
        # attribute docstrings: a string statement right after an assignment
        body = getattr(node, "body", None)
        if isinstance(body, list):
            for prev, stmt in zip(body, body[1:]):
                if (isinstance(prev, ast.Assign | ast.AnnAssign) and isinstance(stmt, ast.Expr)
                        and isinstance(stmt.value, ast.Constant)
                        and isinstance(stmt.value.value, str)):
                    parts.append(stmt.value.value)
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            parts.append(tok.string)
    return "\n".join(parts)


def _tracked_names(root: Path) -> set[str]:
    skip = {".git", ".venv", "node_modules", "__pycache__"}
    names = set()
    for p in root.rglob("*.md"):
        if not skip.intersection(p.relative_to(root).parts):
            names.add(p.name)
    return names


def broken_links(page: Path, root: Path = ROOT) -> list[str]:
    """Relative Markdown links of ``page`` whose target does not exist."""
    out = []
    for target in _LINK.findall(page.read_text(encoding="utf-8")):
        if _URL.match(target) or target.startswith(("#", "mailto:")):
            continue
        path = target.split("#", 1)[0]
        if path and not (page.parent / path).exists():
            out.append(f"{page.relative_to(root)}: link ({target}) leads nowhere")
    return out


def broken_md_mentions(text: str, where: Path, root: Path = ROOT,
                       names: set[str] | None = None) -> list[str]:  # fmt: skip
    """``*.md`` names in ``text`` (written in file ``where``) that name no file."""
    names = _tracked_names(root) if names is None else names
    out = []
    for name in _MD.findall(_URL.sub(" ", text)):
        if "/" in name:
            ok = (root / name).is_file() or (where.parent / name).is_file()
        else:
            ok = name in names or name in EXTERNAL_DOCUMENTS
        if not ok:
            out.append(f"{where.relative_to(root)}: names {name}, which the repository lacks")
    return out


def _module_file(root: Path, parts: list[str]) -> Path | None:
    base = root.joinpath(*parts)
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    if base.with_suffix(".py").is_file():
        return base.with_suffix(".py")
    return None


def _top_level_names(path: Path) -> set[str]:
    names = set()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Assign):
            names.update(t.id for t in node.targets if isinstance(t, ast.Name))
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
        elif isinstance(node, ast.ImportFrom | ast.Import):
            names.update((a.asname or a.name).split(".")[0] for a in node.names)
    return names


def broken_module_paths(text: str, where: Path, root: Path = ROOT) -> list[str]:
    """File paths (``irujax/x.py``, ``irujax/io/``, ``irujax/x.py:name``) and dotted names
    (``irujax.x.name``) in ``text`` that do not exist."""
    out = []
    rel = where.relative_to(root)
    for path, name in _PATH.findall(text):
        path = path.rstrip(".")  # a sentence's full stop
        target = root / path
        if not target.exists():
            out.append(f"{rel}: names {path}, which does not exist")
        elif name and target.suffix == ".py" and name not in _top_level_names(target):
            out.append(f"{rel}: names {path}:{name}, which {path} does not define")
    for dotted in _DOTTED.findall(text):
        parts = dotted.split(".")
        k = len(parts)
        while k > 0 and _module_file(root, parts[:k]) is None:
            k -= 1
        module = _module_file(root, parts[:k]) if k else None
        if module is None or k < min(2, len(parts)):
            out.append(f"{rel}: names {dotted}, which is no module of the repository")
        elif k < len(parts) and parts[k] not in _top_level_names(module):
            out.append(f"{rel}: names {dotted}, but {'.'.join(parts[:k])} defines no "
                       f"{parts[k]}")
    return out


def test_every_relative_markdown_link_resolves():
    pages = markdown_pages()
    assert ROOT / "docs" / "architecture.md" in pages
    problems = [p for page in pages for p in broken_links(page)]
    assert not problems, "\n".join(problems)


def test_every_markdown_file_named_in_docs_and_code_exists():
    names = _tracked_names(ROOT)
    problems = [p for page in markdown_pages()
                for p in broken_md_mentions(page.read_text(encoding="utf-8"), page, names=names)]
    for f in python_files():
        problems += broken_md_mentions(prose_of_python(f.read_text(encoding="utf-8")), f,
                                       names=names)  # fmt: skip
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("page", MODULE_PAGES)
def test_module_paths_of_the_architecture_pages_exist(page):
    path = ROOT / page
    problems = broken_module_paths(path.read_text(encoding="utf-8"), path)
    assert not problems, "\n".join(problems)


def test_the_checks_catch_bad_references(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "irujax" / "io").mkdir(parents=True)
    (tmp_path / "irujax" / "__init__.py").write_text("")
    (tmp_path / "irujax" / "io" / "__init__.py").write_text("from irujax.io.pcd import read_pcd\n")
    (tmp_path / "irujax" / "io" / "pcd.py").write_text("def read_pcd(path):\n    pass\n")
    (tmp_path / "docs" / "real.md").write_text("x")
    page = tmp_path / "docs" / "page.md"
    page.write_text(
        "[ok](real.md) [ok](real.md#part) [web](https://example.org/GONE.md) [bad](gone.md)\n"
        "See docs/real.md, real.md, METRICS.md and docs/FORMATS.md.\n"
        "`irujax/io/pcd.py`, `irujax/io/`, `irujax/io/pcd.py:read_pcd`, `irujax.io.read_pcd`\n"
        "`irujax/fusion.py`, `irujax/io/pcd.py:write_pcd`, `irujax.io.write_pcd`, "
        "`irujax.stages`\n")
    text = page.read_text()
    assert broken_links(page, tmp_path) == ["docs/page.md: link (gone.md) leads nowhere"]
    names = _tracked_names(tmp_path)
    assert broken_md_mentions(text, page, tmp_path, names) == [
        "docs/page.md: names gone.md, which the repository lacks",
        "docs/page.md: names METRICS.md, which the repository lacks",
        "docs/page.md: names docs/FORMATS.md, which the repository lacks",
    ]
    assert broken_module_paths(text, page, tmp_path) == [
        "docs/page.md: names irujax/fusion.py, which does not exist",
        "docs/page.md: names irujax/io/pcd.py:write_pcd, which irujax/io/pcd.py does not "
        "define",
        "docs/page.md: names irujax.io.write_pcd, but irujax.io defines no write_pcd",
        "docs/page.md: names irujax.stages, which is no module of the repository",
    ]
    code = tmp_path / "irujax" / "io" / "pcd.py"
    source = ('"""Reads PCD (FORMATS.md section 3)."""\n'
              'X = 1\n"""Attribute doc citing STYLE.md."""\n'
              'def f():\n    return "a message naming OTHER.md"  # see DESIGN.md\n')
    assert broken_md_mentions(prose_of_python(source), code, tmp_path, names) == [
        f"irujax/io/pcd.py: names {n}, which the repository lacks"
        for n in ("FORMATS.md", "STYLE.md", "DESIGN.md")
    ]
