"""The layout the README and docs/architecture.md describe is the tree's: every package of
``hitl_bridge`` has its row in the README's "Layout" table and its place in the import
contract's layers, every subpackage is named in its package's row, and every module opens
with a docstring whose first line says what it holds."""

from __future__ import annotations

import ast
import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "hitl_bridge"


def _layout_rows() -> dict[str, str]:
    """The README's Layout table: ``hitl_bridge/<pkg>/`` -> the row's "what" cell."""
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## Layout\n", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        m = re.match(r"\| `(hitl_bridge/[a-z_]+/)` \| (.*?) \|", line)
        if m:
            rows[m.group(1)] = m.group(2)
    return rows


def _packages() -> list[Path]:
    return sorted(p.parent for p in PKG.glob("*/__init__.py"))


def test_every_package_has_its_layout_row_and_layer() -> None:
    rows = _layout_rows()
    names = {f"hitl_bridge/{p.name}/" for p in _packages()}
    assert set(rows) == names  # no package missing, no row for a package that is gone
    layers = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"][
        "contracts"][0]["layers"]
    in_layers = {name.strip() for layer in layers for name in layer.split("|")}
    assert in_layers == {f"hitl_bridge.{p.name}" for p in _packages()}


def test_every_subpackage_is_named_in_its_packages_row() -> None:
    rows = _layout_rows()
    subs = sorted(p.parent for p in PKG.glob("*/*/__init__.py"))
    assert subs  # attitude/, estimation/, commander/, gcs/
    for sub in subs:
        row = rows[f"hitl_bridge/{sub.parent.name}/"]
        assert f"`{sub.name}/`" in row, f"{sub.relative_to(ROOT)} is not in the layout table"


@pytest.mark.parametrize("path", sorted(PKG.rglob("*.py")), ids=lambda p: str(p.relative_to(PKG)))
def test_every_module_says_what_it_holds(path: Path) -> None:
    doc = ast.get_docstring(ast.parse(path.read_text()))
    assert doc, f"{path.relative_to(ROOT)} has no module docstring"
    first = doc.splitlines()[0].strip()
    # a sentence about the content, not a placeholder such as "sim package."
    assert len(first.split()) >= 4 and not first.lower().endswith("package."), first
