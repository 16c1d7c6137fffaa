"""The docs' maps of the package match the tree: the README's Layout section and docs/development.md's layers."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "grader"


def _section(text: str, title: str) -> str:
    start = text.index(f"## {title}\n")
    end = text.find("\n## ", start + 1)
    return text[start:] if end == -1 else text[start:end]


def test_readme_layout_names_every_subpackage_and_data_folder():
    layout = _section((ROOT / "README.md").read_text(), "Layout")
    subpackages = sorted(p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file() and p.name != "data")
    data = sorted(p.name for p in (PACKAGE / "data").iterdir() if p.is_dir() and p.name != "__pycache__")
    assert len(subpackages) >= 10 and "scenes" in data
    assert [name for name in subpackages if f"`{name}/`" not in layout] == []
    assert [name for name in data if f"`{name}/`" not in layout] == []
    for folder in ("scripts", "examples", "docs", "tests"):
        assert (ROOT / folder).is_dir() and f"`{folder}/`" in layout
    for script in (ROOT / "scripts").iterdir():
        assert f"`{script.name}`" in layout, script.name


def test_development_guide_lists_the_layers_of_the_import_contract():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    (contract,) = [c for c in config["tool"]["importlinter"]["contracts"] if c["type"] == "layers"]
    layers = [name.strip() for layer in contract["layers"] for name in layer.split("|")]
    guide = (ROOT / "docs" / "development.md").read_text().splitlines()
    rows = [line for line in guide if line.startswith("| `grader.")]
    documented = [re.findall(r"`(grader\.[a-z_]+)`", row.split("|")[1]) for row in rows]
    assert [name for names in documented for name in names] == layers
