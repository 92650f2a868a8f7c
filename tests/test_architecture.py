"""Layering (docs/architecture.md): the numeric core imports no CLI, service, twin,
plotting or I/O stack (as hapsira does), the chains know nothing of each other, and
the configuration schema is read only by ``from_config`` constructors."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "src" / "antenna_metrology"
# pointing (issue 16): chain level, from structure to sky (optics, budgets, pointing terms);
# it combines no chain: the twin feeds it the chains' outputs
CHAINS = ["psd", "fbg", "hexapod", "encoders", "pointing"]
CORE = ["frames.py", "errors.py", "results.py", "units.py", *CHAINS]
FORBIDDEN = (
    "antenna_metrology.cli",
    "antenna_metrology.service",
    "antenna_metrology.twin",
    "antenna_metrology.report",
    "antenna_metrology.config.loader",
    "antenna_metrology.config.examples",
    "click",
    "matplotlib",
    "pyarrow",
    "antenna_metrology.io",
)


def _files(entry: str):
    p = PKG / entry
    yield from ([p] if p.is_file() else sorted(p.rglob("*.py")))


def _imports(path: Path):
    """Every module name ``path`` imports, relative imports resolved, with the
    line and whether the import is under ``if TYPE_CHECKING:``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    pkg_parts = ["antenna_metrology", *path.relative_to(PKG).parent.parts]
    typing_only = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            typing_only.update(id(n) for b in node.body for n in ast.walk(b))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, node.lineno, id(node) in typing_only
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg_parts[: len(pkg_parts) - node.level + 1]
                name = ".".join([*base, node.module] if node.module else base)
            else:
                name = node.module or ""
            yield name, node.lineno, id(node) in typing_only


def _hits(name: str, prefixes) -> bool:
    return any(name == x or name.startswith(x + ".") for x in prefixes)


def test_core_sources_import_nothing_forbidden():
    bad = [
        f"{f.relative_to(PKG)}:{line} imports {name}"
        for entry in CORE
        for f in _files(entry)
        for name, line, _ in _imports(f)
        if _hits(name, FORBIDDEN)
    ]
    assert not bad, bad


@pytest.mark.parametrize("chain", CHAINS)
def test_chains_do_not_import_each_other(chain):
    others = [f"antenna_metrology.{c}" for c in CHAINS if c != chain]
    bad = [
        f"{f.relative_to(PKG)}:{line} imports {name}"
        for f in _files(chain)
        for name, line, _ in _imports(f)
        if _hits(name, others)
    ]
    assert not bad, bad


@pytest.mark.parametrize("chain", CHAINS)
def test_chains_read_the_schema_only_in_annotations(chain):
    # the schema (pydantic) is compiled by from_config constructors that read it by
    # attribute: its types may be named under `if TYPE_CHECKING:`, never imported to run
    bad = [
        f"{f.relative_to(PKG)}:{line} imports {name} at run time"
        for f in _files(chain)
        for name, line, typing_only in _imports(f)
        if _hits(name, ("pydantic", "antenna_metrology.config")) and not typing_only
    ]
    assert not bad, bad


def test_importing_the_chains_loads_no_schema():
    code = (
        "import sys, antenna_metrology.psd, antenna_metrology.fbg, antenna_metrology.hexapod, "
        "antenna_metrology.encoders, antenna_metrology.pointing\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'pydantic' "
        "or m.startswith('antenna_metrology.config')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_importing_core_loads_no_forbidden_module():
    code = (
        "import sys, antenna_metrology.frames, antenna_metrology.psd, antenna_metrology.fbg, "
        "antenna_metrology.hexapod, antenna_metrology.encoders, antenna_metrology.config\n"
        "print([m for m in sys.modules if m.split('.')[0] in {'click','matplotlib','pyarrow'} "
        "or m.startswith(('antenna_metrology.cli', 'antenna_metrology.service', "
        "'antenna_metrology.twin'))])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# the live path's layers: pipeline (sources, processors, fusion) < service (store, monitor,
# TANGO) < cli; neither of the lower two knows the command line, nor the pipeline the service
@pytest.mark.parametrize(
    "layer,above",
    [
        ("pipeline", ("antenna_metrology.service", "antenna_metrology.cli", "click", "matplotlib")),
        ("service", ("antenna_metrology.cli", "click", "matplotlib")),
        (
            "twin",
            ("antenna_metrology.service", "antenna_metrology.cli", "antenna_metrology.pipeline"),
        ),
    ],
)
def test_live_layers_import_only_downwards(layer, above):
    bad = [
        f"{f.relative_to(PKG)}:{line} imports {name}"
        for f in _files(layer)
        for name, line, _ in _imports(f)
        if _hits(name, above)
    ]
    assert not bad, bad
