"""The CLI as a new user meets it: defaults in --help, run directories, bad input as one line, saved configs,
periodic videos, the config listing."""

from __future__ import annotations

import argparse
import json

import pytest

from astrostab.cli import build_parser, main

TINY = ["--set", "runner.num_steps_per_env=8", "--set", "runner.save_interval=1", "--num-envs", "4",
        "--set", "env.sim.num_threads=1"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A 1-iteration run of the default recipe, with a video at iteration 1."""
    d = tmp_path_factory.mktemp("cli") / "run"
    assert main(["train", "--seed", "3", "--iterations", "1", "--run-dir", str(d), "--video-every", "1", *TINY]) == 0
    return d


def _one_line_error(capsys, *needles):
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for n in needles:
        assert n in err, err
    return err


def _options_without_a_default(parser) -> list[str]:
    """Options of `parser` whose --help line says no default, or says `None` where it should say what None means."""
    bad = []
    for action in parser._actions:
        if not action.option_strings or action.default is argparse.SUPPRESS or action.required:
            continue
        formatter = parser._get_formatter()
        text = " ".join(formatter._format_action(action).split())
        if "default" not in text or "default: None" in text:
            bad.append(f"{action.option_strings[-1]}: {text!r}")
    return bad


def test_help_of_every_command_shows_every_default():
    """Each optional argument's --help line names its default; a None default says what it means."""
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    commands = {"model", "demo", "train", "distill", "config", "eval", "plot", "play", "export", "bench"}
    assert commands <= set(sub.choices)
    bad = {name: missing for name, p in sub.choices.items() if (missing := _options_without_a_default(p))}
    assert not bad, bad
    help_text = " ".join(sub.choices["eval"].format_help().split())
    assert "(default: 42 603 9049)" in help_text and "(default: final)" in help_text


def test_deploy_example_help_shows_every_default(monkeypatch):
    import importlib.util
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "examples" / "deploy_mujoco.py"
    spec = importlib.util.spec_from_file_location("deploy_mujoco_help", script)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "deploy_mujoco_help", module)  # its dataclasses look themselves up there
    spec.loader.exec_module(module)
    assert _options_without_a_default(module.build_parser()) == []


def test_commands_that_evaluate_a_policy_default_to_the_final_level():
    parser = build_parser()
    for argv in (["eval", "--checkpoint", "x"], ["play", "--checkpoint", "x"], ["plot"], ["demo"]):
        assert parser.parse_args(argv).level == "final", argv
    assert parser.parse_args(["eval", "--checkpoint", "x", "--level", "max-reached"]).level == "max-reached"


def _config_into(reader: list[str] | None) -> tuple[int, str, str]:
    """`astrostab config | reader` (None: a reader that has gone before the first line): exit, stderr, reader's out."""
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "astrostab.cli", "config"]
    writer = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    if reader is None:
        writer.stdout.close()
        out = ""
    else:
        head = subprocess.Popen(reader, stdin=writer.stdout, stdout=subprocess.PIPE, text=True)
        writer.stdout.close()  # head holds the only read end: when it exits, the pipe is closed
        out = head.communicate(timeout=120)[0]
    err = writer.stderr.read().decode()
    return writer.wait(timeout=120), err, out


def test_config_into_head_ends_quietly():
    """`astrostab config | head -1`: the first line, then exit 0 and nothing on stderr (no Broken pipe)."""
    code, err, out = _config_into(["head", "-1"])
    assert (code, err) == (0, ""), err
    assert out.startswith("# task stabilize, preset cpu") and len(out.splitlines()) == 1
    code, err, _ = _config_into(None)  # the reader gone before the first write: a broken pipe for certain
    assert (code, err) == (0, ""), err


def test_video_every_writes_an_mp4_into_the_run_directory(run):
    videos = sorted((run / "videos").glob("it_*.mp4"))
    assert [v.name for v in videos] == ["it_00001.mp4"] and videos[0].stat().st_size > 1000


def test_eval_play_and_export_accept_a_run_directory(run, tmp_path, capsys):
    assert main(["eval", "--checkpoint", str(run), "--seeds", "5", "--episodes", "1", "--level", "1"]) == 0
    assert "level 1" in capsys.readouterr().out
    assert main(["export", "--checkpoint", str(run), "--out", str(tmp_path / "exp")]) == 0
    assert (tmp_path / "exp" / "policy_contract.json").is_file()


def test_a_level_that_does_not_exist_is_one_line(run, capsys):
    assert main(["eval", "--checkpoint", str(run), "--level", "99", "--episodes", "1"]) == 2
    _one_line_error(capsys, "level 99 does not exist", "1 to 21")


def test_an_empty_directory_is_not_a_checkpoint(tmp_path, capsys):
    assert main(["eval", "--checkpoint", str(tmp_path)]) == 2
    _one_line_error(capsys, str(tmp_path), "without checkpoints")


def test_play_to_an_unwritable_path_is_one_line_before_any_work(run, capsys):
    assert main(["play", "--checkpoint", str(run), "--out", "/proc/astrostab/episode.mp4"]) == 2
    _one_line_error(capsys, "--out /proc/astrostab/episode.mp4")


def test_train_from_a_saved_config(run, tmp_path, capsys):
    again = tmp_path / "again"
    assert main(["train", "--config", str(run / "config.json"), "--iterations", "1", "--run-dir", str(again)]) == 0
    assert json.loads((again / "config.json").read_text()) == json.loads((run / "config.json").read_text())
    (tmp_path / "bad.json").write_text("{not json")
    assert main(["train", "--config", str(tmp_path / "bad.json")]) == 2
    _one_line_error(capsys, "bad.json", "not JSON")


def test_wandb_without_its_package_is_one_line(tmp_path, capsys):
    import importlib.util

    if importlib.util.find_spec("wandb") is None:  # with wandb installed, the run would log to W&B
        assert main(["train", "--iterations", "1", "--run-dir", str(tmp_path / "w"), "--logger", "wandb", *TINY]) == 2
        _one_line_error(capsys, "--logger wandb", "wandb")


@pytest.mark.parametrize("task", ["stabilize", "reorient"])
def test_config_lists_every_key_with_range_and_meaning(task, capsys):
    from astrostab.config import describe
    from astrostab.tasks import get_task

    assert main(["config", "--task", task]) == 0
    out = capsys.readouterr().out.splitlines()
    rows = describe(get_task(task).train_cfg())
    assert len(out) == len(rows) + 1
    assert all(doc for *_, doc in rows), [k for k, *_, d in rows if not d]
    assert any(line.startswith("task ") and task in line for line in out)


def test_table3_puts_the_papers_figure_beside_ours():
    from astrostab.eval.protocol import table3

    res = {"policy": "trained", "seeds": {"42": {"success_rate": 0.7}, "5": {"success_rate": 0.5}}}
    lines = table3([res], paper=True).splitlines()
    assert lines[0].split() == ["seed", "trained", "paper"]
    assert lines[1].split() == ["42", "70.0%", "62.0%"] and lines[2].split() == ["5", "50.0%", "-"]


def test_train_without_a_run_dir_names_it_after_task_preset_seed_and_a_smaller_size(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["train", "--iterations", "1", *TINY]) == 0
    assert (tmp_path / "runs" / "stabilize_cpu_42_4x1" / "model_latest.pt").is_file(), "a smoke run's own folder"
    capsys.readouterr()
    assert main(["train", "--iterations", "1", *TINY, "--run-dir", "runs/stabilize_cpu_42_4x1"]) == 2
    assert "already holds a run" in capsys.readouterr().err, "a fresh run never writes into another's folder"
