"""README's commands run as written: its Python snippets execute, and every shell line parses with the CLI."""

from __future__ import annotations

import importlib.util
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from astrostab.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README, re.S)


def shell_lines() -> list[list[str]]:
    lines = []
    for block in blocks("bash"):
        for line in block.splitlines():
            cmd = line.split("  #")[0].strip()
            if cmd:
                lines.append(shlex.split(cmd))
    return lines


def test_readme_has_the_two_commands_first_and_its_snippets():
    assert shell_lines()[:2] == [["make", "demo"], ["make", "test"]]
    assert blocks("python"), "the README shows the Python API"


@pytest.mark.parametrize("argv", [a for a in shell_lines() if a[0] == "astrostab"], ids=" ".join)
def test_every_astrostab_line_parses_with_the_cli(argv):
    args = build_parser().parse_args(argv[1:])
    assert callable(args.fn)


def test_the_deploy_line_parses_with_the_example_and_shipped_paths_exist():
    spec = importlib.util.spec_from_file_location("deploy_mujoco", ROOT / "examples" / "deploy_mujoco.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["deploy_mujoco"] = mod  # its dataclasses look their module up by name
    try:
        spec.loader.exec_module(mod)
    finally:
        del sys.modules["deploy_mujoco"]
    deploy = [a for a in shell_lines() if a[:2] == [".venv/bin/python", "examples/deploy_mujoco.py"]]
    assert deploy and mod.build_parser().parse_args(deploy[0][2:]).episodes == 150
    for path in re.findall(r"src/astrostab/assets/policies/\w+\.pt", README):
        assert (ROOT / path).is_file(), path


def test_the_python_snippet_runs_as_pasted_into_a_fresh_interpreter(tmp_path):
    """In a subprocess without the test session's MUJOCO_GL, as a user pastes it (headless here)."""
    code = "\n".join(blocks("python")) + (
        "\nassert rew.shape == (64,) and frames[0].shape == (480, 640, 3)\nenv.close(); vec.close()\nprint('ok')\n")
    script = tmp_path / "snippet.py"
    script.write_text(code)
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-2000:]
