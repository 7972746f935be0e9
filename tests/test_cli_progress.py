"""Long commands say what they will do and how long before they start, show progress, keep what they measured;
an existing output is replaced with a `replacing PATH` note, never silently."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import astrostab.bench as bench
from astrostab.cli import main

SHIPPED = str(Path(__file__).resolve().parents[1] / "src" / "astrostab" / "assets" / "policies" / "stabilize.pt")


def _fake_row(num_envs: int, nthread: int, *args, **kwargs) -> dict:
    """What `measure_case` returns, without measuring (the driver around it is under test)."""
    return {"num_envs": num_envs, "threads": nthread, "steps": args[1], "sps": {"raw": 100.0, "env": 80.0},
            "ratio_to_raw": {"env": 0.8}, "raw_physics_steps_per_s": 1000.0,
            "raw_physics_steps_per_s_per_thread": 1000.0}


def test_bench_prints_its_plan_and_a_line_per_configuration(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(bench, "measure_case", _fake_row)
    out = tmp_path / "b.json"
    argv = ["bench", "--envs", "4", "8", "--threads", "1", "--repeats", "2", "--components", "raw", "env",
            "--no-rss", "--json", str(out)]
    assert main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("bench: 2 env counts x 1 thread counts = 2 configurations, each the best of 2 "
                               "rounds of [5000, 2500] policy steps (raw, env): about "), lines[0]
    assert any(line.startswith("[1/2] envs 4, threads 1, 5000 steps x 2 rounds (about ") for line in lines)
    assert any(line.startswith("[2/2] done in ") and "about 0 s left" in line for line in lines), lines
    assert not any(line.startswith("replacing") for line in lines)
    result = json.loads(out.read_text())
    assert result["complete"] is True and [r["num_envs"] for r in result["rows"]] == [4, 8]
    assert main(argv) == 0  # again: both outputs are replaced, and say so
    lines = capsys.readouterr().out.splitlines()
    assert lines[:2] == [f"replacing {out}", f"replacing {out.with_suffix('.png')}"]


def test_a_killed_bench_keeps_the_configurations_it_measured(tmp_path, monkeypatch):
    calls = []

    def measure(*args, **kwargs):
        calls.append(args[0])
        if len(calls) == 2:
            raise KeyboardInterrupt  # killed in the middle of the second configuration
        return _fake_row(*args, **kwargs)

    monkeypatch.setattr(bench, "measure_case", measure)
    out = tmp_path / "b.json"
    with pytest.raises(KeyboardInterrupt):
        bench.run([4, 8], steps=3, repeats=1, threads=1, json_path=str(out), components=("raw",), rss=False)
    result = json.loads(out.read_text())
    assert result["complete"] is False and [r["num_envs"] for r in result["rows"]] == [4]
    assert [p.name for p in tmp_path.iterdir()] == ["b.json"]  # no temp file left beside it


def test_bench_estimate_grows_with_the_work():
    small = bench.estimate_case_s(64, 1, 10, 1, 60, ("raw",))
    assert 0 < small < bench.estimate_case_s(64, 1, 10, 3, 60, ("raw",))
    assert small < bench.estimate_case_s(64, 1, 10, 1, 60, ("raw", "env", "ppo", "train"))
    assert bench.duration(40) == "40 s" and bench.duration(210) == "3.5 min" and bench.duration(7200) == "2.0 h"


def test_plot_robustness_says_how_many_episodes_and_shows_progress(tmp_path, capsys):
    argv = ["plot", "--checkpoint", SHIPPED, "--robustness", "--speeds", "0.05", "--tilts", "5", "10",
            "--cell-episodes", "1", "--out", str(tmp_path)]
    assert main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    plan = next(i for i, line in enumerate(lines) if line.startswith("robustness map:"))
    assert lines[plan].startswith("robustness map: 1 speeds x 2 tilts x 1 episodes = 2 episodes at the final level "
                                  "(about "), lines
    assert lines[plan + 1].startswith("  speed 0.05 m/s done: 2/2 cells, 2 episodes, ") and "left" in lines[plan + 1]
    assert lines[-1] == f"wrote {tmp_path / 'robustness_map.png'}"
    assert main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[:2] == [f"replacing {tmp_path / 'figure3.png'}", f"replacing {tmp_path / 'robustness_map.png'}"]


def test_model_export_and_eval_say_what_they_replace(tmp_path, capsys):
    xml = tmp_path / "m.xml"
    assert main(["model", "--export", str(xml)]) == 0
    assert capsys.readouterr().out.splitlines() == [f"wrote {xml}"]
    assert main(["model", "--export", str(xml)]) == 0
    assert capsys.readouterr().out.splitlines() == [f"replacing {xml}", f"wrote {xml}"]

    export = tmp_path / "export"
    export.mkdir()
    (export / "policy.onnx").write_text("an older export")
    assert main(["export", "--checkpoint", SHIPPED, "--out", str(export)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[:2] == [f"replacing {export / 'policy.onnx'}", f"wrote onnx: {export / 'policy.onnx'}"]
    assert (export / "policy.onnx").read_bytes() != b"an older export"

    result = tmp_path / "eval.json"
    result.write_text("{}")
    assert main(["eval", "--checkpoint", SHIPPED, "--seeds", "1", "--episodes", "1", "--json", str(result)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"replacing {result}"
    assert lines[1].startswith("level 21 (final)")  # the default level is the final one
    assert json.loads(result.read_text())["final_level"] is True
