"""The folder tree is the architecture: each layer imports only from the layers below it.

    base (pipeline/skeleton.py, motion.py, body_frame.py, errors.py, npzfile.py)
      mocap ⟂ models ⟂ vision      (side by side: none imports another)
        stream                     (the product at run time)
          evaluation               (instruments that measure the product)
            service                (the command line and the HTTP service)

Every import is read from the source (function-local ones too), so a dependency hidden inside a
function breaks the rule as loudly as one at the top of a module.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

#: Each layer and the layers it may import from (besides itself).
ALLOWED = {
    "base": set(),
    "mocap": {"base"},
    "models": {"base"},
    "vision": {"base"},
    "stream": {"base", "mocap", "models", "vision"},
    "evaluation": {"base", "mocap", "models", "vision", "stream"},
    "service": {"base", "mocap", "models", "vision", "stream", "evaluation"},
}


def layer_of(module: str) -> str:
    """``pipeline.vision.apf`` → ``vision``; modules directly under ``pipeline`` are ``base``."""
    parts = module.split(".")
    if parts[0] == "service":
        return "service"
    if len(parts) > 1 and parts[1] in ALLOWED:
        return parts[1]
    return "base"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def is_module(name: str) -> bool:
    path = REPO / Path(*name.split("."))
    return path.is_dir() or path.with_suffix(".py").is_file()


def imports_of(path: Path, source: str | None = None) -> list[tuple[int, str]]:
    """``(line, module)`` of every project module that ``path`` (or ``source`` as if it were at
    ``path``) imports, relative imports resolved."""
    module = module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    source = path.read_text() if source is None else source
    for node in ast.walk(ast.parse(source, filename=str(path))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            # `from pipeline import vision` imports the subpackage: judge each name too.
            found += [(node.lineno, target)]
            found += [(node.lineno, f"{target}.{a.name}") for a in node.names if is_module(f"{target}.{a.name}")]
        elif isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
    return [(line, name) for line, name in found if name.split(".")[0] in ("pipeline", "service")]


def upward_imports(path: Path, source: str | None = None) -> list[str]:
    """The imports of ``path`` that its layer may not make, as ``file:line imports module (layer)``."""
    here = layer_of(module_name(path))
    return [f"{path.relative_to(REPO)}:{line} imports {target} ({layer_of(target)})"
            for line, target in imports_of(path, source)
            if layer_of(target) != here and layer_of(target) not in ALLOWED[here]]


SOURCES = sorted(p for top in ("pipeline", "service") for p in (REPO / top).rglob("*.py"))


def test_every_module_is_in_a_layer():
    assert {layer_of(module_name(p)) for p in SOURCES} == set(ALLOWED)


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(REPO)))
def test_imports_point_down_the_layers(path):
    here = layer_of(module_name(path))
    upward = upward_imports(path)
    assert not upward, f"{here} may import only from {sorted(ALLOWED[here]) or 'nothing else'}:\n" + "\n".join(upward)


@pytest.mark.parametrize("source, caught", [
    ("from ..stream import stages\n", ["pipeline/vision/apf.py:1 imports pipeline.stream (stream)",
                                        "pipeline/vision/apf.py:1 imports pipeline.stream.stages (stream)"]),
    ("def f():\n    from pipeline.models import pca\n", ["pipeline/vision/apf.py:2 imports pipeline.models (models)",
                                                          "pipeline/vision/apf.py:2 imports pipeline.models.pca (models)"]),
    ("from .. import skeleton\nfrom .camera import Camera\n", []),
])
def test_the_check_catches_an_upward_import(source, caught):
    assert upward_imports(REPO / "pipeline" / "vision" / "apf.py", source) == caught
