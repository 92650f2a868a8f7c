"""Every ``python`` code block of the README and docs/ runs as written.

The blocks are what a new user copies first; running them keeps them true when
names change. Each document's blocks run in order in one namespace (a later
block may use an earlier one's names), in a temporary folder (they write plots).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def _blocks(path: Path) -> list[str]:
    return BLOCK.findall(path.read_text(encoding="utf-8"))


WITH_CODE = [p for p in DOCS if _blocks(p)]


def test_the_readme_and_every_chain_document_have_runnable_code():
    names = {p.name for p in WITH_CODE}
    assert {"README.md", "psd.md", "fbg.md", "hexapod.md", "encoders.md"} <= names, names


@pytest.mark.parametrize("doc", WITH_CODE, ids=[p.name for p in WITH_CODE])
def test_code_blocks_run(doc, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "__doc_example__"}
    for i, code in enumerate(_blocks(doc)):
        try:
            exec(compile(code, f"{doc.name}[block {i + 1}]", "exec"), namespace)
        except Exception as exc:  # pragma: no cover - the message is the point
            pytest.fail(f"{doc.name}, python block {i + 1} fails: {type(exc).__name__}: {exc}")
