"""Tests of the documentation: the plugin guide's example plugin, hook and API coverage."""

from __future__ import annotations

import ast
import io
import re
import sys
import tokenize
from pathlib import Path

import pytest

import pmcal
import pmcal.hookspecs
import pmcal.testing

DOCS = Path(__file__).resolve().parents[1] / "docs"
EXAMPLE = DOCS / "plugin_example"


def _docs_text(pattern: str = "**/*.rst") -> str:
    return "\n".join(p.read_text(encoding="utf-8") for p in DOCS.glob(pattern) if "_build" not in p.parts)


def _fake_dist(root: Path, dist: str, ep_name: str, module: str) -> None:
    """A ``*.dist-info`` folder declaring ``ep_name = module`` in the ``pmcal`` group."""
    di = root / f"{dist.replace('-', '_')}-0.1.0.dist-info"
    di.mkdir()
    (di / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1.0\n")
    (di / "entry_points.txt").write_text(f"[pmcal]\n{ep_name} = {module}\n")


@pytest.fixture
def installed_example(tmp_path, monkeypatch):
    """The plugin guide's example, installed the way a third-party package is."""
    _fake_dist(tmp_path, "pmcal-2rpr", "planar-2rpr", "pmcal_2rpr")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.syspath_prepend(str(EXAMPLE))
    monkeypatch.delitem(sys.modules, "pmcal_2rpr", raising=False)
    monkeypatch.delenv("PMCAL_DISABLE_PLUGIN_AUTOLOAD", raising=False)
    monkeypatch.delenv("PMCAL_BLOCK_PLUGINS", raising=False)
    return tmp_path


def test_example_plugin_is_discovered_and_passes_the_compliance_kit(installed_example):
    registry = pmcal.Registry(strict=True)
    assert "planar-2rpr" in registry.names()
    info = registry.provider("planar-2rpr")
    assert info.distribution == "pmcal-2rpr" and info.version == "0.1.0"
    spec = registry.spec("planar-2rpr")
    assert spec.name == "planar-2rpr" and spec.leg_names == ("1", "2")
    pmcal.testing.check_mechanism(spec)


def test_example_pyproject_declares_the_entry_point():
    text = (EXAMPLE / "pyproject.toml").read_text(encoding="utf-8")
    assert "[project.entry-points.pmcal]" in text
    assert re.search(r'^planar-2rpr\s*=\s*"pmcal_2rpr"\s*$', text, re.M)


def test_every_hook_is_documented():
    hooks = [name for name in dir(pmcal.hookspecs) if name.startswith("pmcal_")]
    assert hooks, "no hook found in pmcal.hookspecs"
    text = _docs_text()
    for name in hooks:
        assert f"pmcal.hookspecs.{name}" in text or name in text, f"hook {name} is not mentioned in docs/"
    hook_page = (DOCS / "hooks.rst").read_text(encoding="utf-8")
    for name in hooks:
        assert f".. autofunction:: pmcal.hookspecs.{name}" in hook_page, f"hook {name} has no autofunction"


def test_every_public_name_is_in_the_api_reference():
    api = (DOCS / "api.rst").read_text(encoding="utf-8")
    missing = [name for name in pmcal.__all__ if not re.search(rf"(?<![\w.]){re.escape(name)}(?!\w)", api)]
    assert not missing, f"public names missing from docs/api.rst: {missing}"


def test_the_api_reference_names_the_documented_modules():
    api = (DOCS / "api.rst").read_text(encoding="utf-8")
    for module in ("pmcal.testing", "pmcal.plots"):
        assert module in api


def test_the_docs_name_no_local_paths():
    for path in [*DOCS.rglob("*.rst"), *DOCS.rglob("*.py"), *DOCS.rglob("*.txt"), *DOCS.rglob("*.md"),
                 *DOCS.rglob("*.toml")]:
        if "_build" in path.parts or "auto_examples" in path.parts or "generated" in path.parts:
            continue
        text = path.read_text(encoding="utf-8")
        assert "/tmp/" not in text and "/work/" not in text, f"{path.name} names a local path"


def code_lines(path: Path) -> int:
    """Lines of a Python file holding code: not blank, not only a comment, not part of a docstring.

    Counted with ``tokenize`` (the lines any token other than a comment or a line break touches)
    minus the lines of the module, class and function docstrings found with ``ast``.
    """
    text = Path(path).read_text(encoding="utf-8")
    docstrings: set[int] = set()
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
                docstrings.update(range(first.lineno, (first.end_lineno or first.lineno) + 1))
    skip = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT, tokenize.ENCODING,
            tokenize.ENDMARKER}
    lines: set[int] = set()
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type not in skip:
            lines.update(range(tok.start[0], tok.end[0] + 1))
    return len(lines - docstrings)


def test_code_lines_counts_code_only(tmp_path):
    path = tmp_path / "m.py"
    path.write_text('"""Doc\n\nstring."""\n\n# comment\nimport os  # trailing\n\n\ndef f(\n    a,\n):\n'
                    '    """Doc."""\n    s = """not a\n    docstring"""\n    return a\n')
    assert code_lines(path) == 7  # import, def f( / a, / ):, s = (two lines), return


def test_the_guide_example_plugin_is_at_most_40_code_lines():
    assert code_lines(EXAMPLE / "pmcal_2rpr.py") <= 40
