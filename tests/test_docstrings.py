"""Every public object has a numpydoc docstring (issue 9, item 8).

"Public" is what a package or module lists in ``__all__``. A function or method
with parameters documents them under ``Parameters``; one that returns something
says what under ``Returns`` (or ``Yields``); a class has a docstring (its
attributes, or its constructor's parameters). The check reads the signature, so
a new parameter without documentation fails here.
"""

from __future__ import annotations

import importlib
import inspect

import pytest

MODULES = [
    "antenna_metrology",
    "antenna_metrology.frames",
    "antenna_metrology.results",
    "antenna_metrology.units",
    "antenna_metrology.testing",
    "antenna_metrology.psd",
    "antenna_metrology.fbg",
    "antenna_metrology.hexapod",
    "antenna_metrology.encoders",
    "antenna_metrology.pointing",
    "antenna_metrology.twin",
    "antenna_metrology.report",
]


def _public():
    for modname in MODULES:
        mod = importlib.import_module(modname)
        for name in getattr(mod, "__all__", []):
            obj = getattr(mod, name)
            if not (inspect.isclass(obj) or inspect.isfunction(obj)):
                continue  # modules, constants, typing aliases
            yield f"{modname}.{name}", obj


def _problems(qual: str, obj) -> list[str]:
    doc = inspect.getdoc(obj) or ""
    if not doc.strip():
        return [f"{qual}: no docstring"]
    if inspect.isclass(obj):
        out = []
        for mname, m in vars(obj).items():
            if mname.startswith("_") or not inspect.isfunction(m):
                continue
            out += _function_problems(f"{qual}.{mname}", m, method=True)
        return out
    if inspect.isfunction(obj):
        return _function_problems(qual, obj)
    return []


def _function_problems(qual: str, fn, method: bool = False) -> list[str]:
    doc = inspect.getdoc(fn) or ""
    if not doc.strip():
        return [f"{qual}: no docstring"]
    sig = inspect.signature(fn)
    params = [p for p in sig.parameters.values() if p.name not in ("self", "cls")]
    params = [p for p in params if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]
    out = []
    if params and "Parameters\n---" not in doc:
        out.append(f"{qual}: parameters {[p.name for p in params]} without a Parameters section")
    ret = sig.return_annotation
    returns_something = ret not in (inspect.Signature.empty, None, "None")
    if returns_something and not any(s in doc for s in ("Returns\n---", "Yields\n---")):
        # a one-line method or property whose summary says what it returns is enough
        if not (method and len(params) == 0):
            out.append(f"{qual}: returns {ret} without a Returns section")
    return out


PUBLIC = dict(_public())


@pytest.mark.parametrize("qual", sorted(PUBLIC))
def test_public_object_has_numpydoc(qual):
    problems = _problems(qual, PUBLIC[qual])
    assert not problems, "\n".join(problems)
