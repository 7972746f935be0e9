"""The layers of docs/architecture.md hold: each module imports only its own layer and the layers below it.

Two checks: every `import astrostab...` in the source (lazy imports inside functions included) is read from the
AST; and each layer is imported in a fresh interpreter, which must load no module of a higher layer.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "astrostab"

LAYERS: list[tuple[str, ...]] = [
    ("astrostab", "astrostab.config", "astrostab.robot"),  # 1 leaves (and the package facade)
    ("astrostab.sim", "astrostab.render"),  # 2 physics and pictures of it
    ("astrostab.envs",),  # 3 the generic env, MDP kernels, the env that assembles a declared MDP
    ("astrostab.train.config",),  # 4 training dataclasses, no task logic
    ("astrostab.tasks",),  # 5 task declarations and the registry
    ("astrostab.train", "astrostab.teacher"),  # 6 runner, PPO, checkpoints; the teacher stage
    ("astrostab.eval",),  # 7 protocol, records, figures, video, export
    ("astrostab.bench", "astrostab.cli"),  # 8 commands
]

FACADE_LAZY = {"astrostab": {"astrostab.tasks"}}
"""The package's `make_env` imports the tasks when it is called, never at import (checked below)."""


def layer_of(module: str) -> int:
    """The layer of a module: the longest matching prefix in LAYERS wins (train.config before train)."""
    best, depth = -1, -1
    for i, names in enumerate(LAYERS):
        for name in names:
            if (module == name or module.startswith(name + ".")) and name.count(".") > depth:
                best, depth = i, name.count(".")
    assert best >= 0, f"module {module} is in no layer: add it to LAYERS and docs/architecture.md"
    return best


def modules() -> dict[str, Path]:
    out = {}
    for path in sorted(SRC.rglob("*.py")):
        parts = path.relative_to(SRC.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def imports_of(path: Path, module: str) -> set[str]:
    """Every astrostab module `path` imports, at any depth of the file."""
    found = set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "astrostab"}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parent + ([base] if base else []))
            if base.split(".")[0] != "astrostab":
                continue
            for a in node.names:  # `from astrostab.train import config` imports the submodule
                sub = f"{base}.{a.name}"
                found.add(sub if sub in modules() else base)
    return found


def test_every_module_has_a_layer_and_imports_only_its_layer_and_below():
    bad = []
    for module, path in modules().items():
        mine = layer_of(module)
        for target in imports_of(path, module):
            if target in FACADE_LAZY.get(module, set()):
                continue
            if layer_of(target) > mine:
                bad.append(f"{module} (layer {mine + 1}) imports {target} (layer {layer_of(target) + 1})")
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


def test_the_layer_rule_can_fail():
    assert layer_of("astrostab.envs.env") > layer_of("astrostab.sim.rollout")
    assert layer_of("astrostab.train.config") < layer_of("astrostab.tasks") < layer_of("astrostab.train.runner")
    fake = SRC.parent / "_layers_probe.py"
    try:  # a module of the env layer that imports a task, as env.py once did, is caught
        fake.write_text("def f():\n    from astrostab.tasks import get_task\n")
        assert imports_of(fake, "astrostab.envs.probe") == {"astrostab.tasks"}
    finally:
        fake.unlink()


@pytest.mark.parametrize("layer", range(len(LAYERS)))
def test_each_layer_imports_in_a_fresh_interpreter_without_loading_a_higher_one(layer):
    code = (
        "import importlib, json, sys\n"
        f"for m in {list(LAYERS[layer])!r}:\n"
        "    importlib.import_module(m)\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] == 'astrostab')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = json.loads(out.stdout.strip().splitlines()[-1])
    # a package's bare __init__ (a docstring, no imports) is loaded with any of its modules and pulls in nothing
    bare = {m for m, path in modules().items() if path.name == "__init__.py" and not imports_of(path, m)}
    higher = [m for m in loaded if m in modules() and m not in bare and layer_of(m) > layer]
    assert not higher, f"importing layer {layer + 1} {LAYERS[layer]} loaded {higher}"
