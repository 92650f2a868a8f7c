"""The numeric core imports no CLI, service, plotting or I/O stack (as hapsira does)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "src" / "antenna_metrology"
CORE = ["frames.py", "errors.py", "psd", "fbg", "hexapod", "encoders"]
FORBIDDEN = (
    "antenna_metrology.cli",
    "antenna_metrology.service",
    "click",
    "matplotlib",
    "pyarrow",
    "antenna_metrology.io",
    "antenna_metrology.demo",
)


def _core_files():
    for entry in CORE:
        p = PKG / entry
        yield from ([p] if p.is_file() else sorted(p.rglob("*.py")))


def _imports(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    pkg_parts = ["antenna_metrology", *path.relative_to(PKG).parent.parts]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg_parts[: len(pkg_parts) - node.level + 1]
                yield ".".join([*base, node.module] if node.module else base)
            else:
                yield node.module or ""


def test_core_sources_import_nothing_forbidden():
    bad = []
    for f in _core_files():
        for name in _imports(f):
            if any(name == x or name.startswith(x + ".") for x in FORBIDDEN):
                bad.append(f"{f.relative_to(PKG)} imports {name}")
    assert not bad, bad


def test_importing_core_loads_no_forbidden_module():
    code = (
        "import sys, antenna_metrology.frames, antenna_metrology.psd, antenna_metrology.fbg, "
        "antenna_metrology.hexapod, antenna_metrology.encoders, antenna_metrology.config\n"
        "print([m for m in sys.modules if m.split('.')[0] in {'click','matplotlib','pyarrow'} "
        "or m.startswith(('antenna_metrology.cli', 'antenna_metrology.service'))])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
