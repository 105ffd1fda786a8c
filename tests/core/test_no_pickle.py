"""No code path unpickles: every ``.py`` file of the core and the plugins is scanned for the calls
that load pickles (``torch.load`` without ``weights_only=True``, ``pickle.load(s)``,
``weights_only=False``, ``np.load(..., allow_pickle=True)``)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PICKLE_LOADS = {("pickle", "load"), ("pickle", "loads"), ("cPickle", "load"), ("cPickle", "loads")}


def _dotted(node: ast.AST) -> tuple[str, ...]:
    parts: list[str] = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        parts.append(node.id)
    return tuple(reversed(parts))


def _is_const(node: ast.AST | None, value: object) -> bool:
    return isinstance(node, ast.Constant) and node.value is value


def pickle_loads_in(source: str, name: str) -> list[str]:
    """``name:line: what`` for every call in ``source`` that may unpickle."""
    found = []
    for node in ast.walk(ast.parse(source, name)):
        if not isinstance(node, ast.Call):
            continue
        func = _dotted(node.func)
        kw = {k.arg: k.value for k in node.keywords}
        where = f"{name}:{node.lineno}"
        if "weights_only" in kw and not _is_const(kw["weights_only"], True):
            found.append(f"{where}: weights_only is not True")
        elif func[-2:] == ("torch", "load") and "weights_only" not in kw:
            found.append(f"{where}: torch.load( without weights_only=True")
        if func[-2:] in PICKLE_LOADS or func[-1:] == ("Unpickler",):
            found.append(f"{where}: {'.'.join(func)}")
        if func[-1:] == ("load",) and _is_const(kw.get("allow_pickle"), True):
            found.append(f"{where}: allow_pickle=True")
    return found


def test_the_scanner_finds_every_pickle_load() -> None:
    bad = (
        "import pickle, torch, numpy as np\n"
        "torch.load('a', weights_only=False)\n"
        "torch.load('b')\n"
        "pickle.loads(b'')\n"
        "np.load('c', allow_pickle=True)\n"
        "torch.load('d', map_location='cpu', weights_only=True)\n"
    )
    assert [f.split(": ")[0] for f in pickle_loads_in(bad, "x.py")] == ["x.py:2", "x.py:3", "x.py:4", "x.py:5"]


def test_no_source_file_loads_a_pickle() -> None:
    files = sorted([*(ROOT / "src").rglob("*.py"), *ROOT.glob("plugins/*/src/**/*.py")])
    assert len(files) > 50
    found = [f for path in files for f in pickle_loads_in(path.read_text(), str(path.relative_to(ROOT)))]
    assert not found, "code that can unpickle (arbitrary code execution on a crafted file):\n" + "\n".join(found)
