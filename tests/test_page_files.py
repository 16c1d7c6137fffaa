"""The page's shader file pickers offer the extensions the CLI's submission finder accepts (issue 14: `.vs`/`.fs`
were accepted by the page, not by the CLI)."""

from __future__ import annotations

import re
from pathlib import Path, PurePath

import grader.service.routes.pages as pages
from grader.grading.submissions import _PATTERNS

INDEX = Path(pages.__file__).resolve().parent.parent / "static" / "index.html"


def test_the_pages_file_pickers_accept_what_the_cli_finds():
    html = INDEX.read_text()
    for stage, patterns in _PATTERNS.items():
        match = re.search(rf'<input id="{stage}-file"[^>]*\baccept="([^"]+)"', html)
        assert match, f"no file picker for the {stage} shader"
        offered = set(match.group(1).split(","))
        assert offered == {PurePath(p).suffix for p in patterns}, (stage, offered)
