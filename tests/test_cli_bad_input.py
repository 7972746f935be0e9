"""Bad input to every command is one line on stderr naming the bad value, exit status 2, and no work done."""

from __future__ import annotations

from pathlib import Path

import pytest

from astrostab.cli import main

POLICIES = Path(__file__).resolve().parents[1] / "src" / "astrostab" / "assets" / "policies"
SHIPPED = str(POLICIES / "stabilize.pt")
UNWRITABLE = "/proc/astrostab-test"  # a directory nobody can create, root included


@pytest.fixture
def garbage(tmp_path) -> Path:
    """A file that is not a checkpoint."""
    path = tmp_path / "garbage.pt"
    path.write_bytes(b"not a torch archive")
    return path


def _one_line(capfd, argv: list[str], *needles: str) -> str:
    """Run `astrostab argv`: exit 2, nothing on stdout, one line on stderr (fd level: subprocesses too)."""
    assert main(argv) == 2
    out, err = capfd.readouterr()
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"astrostab {argv[0]}: error: "), err
    for needle in needles:
        assert needle in lines[0], err
    assert out == "", out  # refused before any work: no "replacing" or "wrote" line
    return lines[0]


def test_model_export_into_an_unwritable_place(capfd, tmp_path):
    _one_line(capfd, ["model", "--export", "/proc/astrostab.xml"], "--export /proc/astrostab.xml: cannot write")
    _one_line(capfd, ["model", "--export", f"{UNWRITABLE}/m.xml"], f"--export {UNWRITABLE}/m.xml: cannot write")
    _one_line(capfd, ["model", "--export", str(tmp_path)], f"--export {tmp_path}: cannot write", "directory")


def test_distill_missing_table_and_bad_checkpoints(capfd, tmp_path, garbage):
    run = tmp_path / "run"
    _one_line(capfd, ["distill", "--run-dir", str(run), "--table", str(tmp_path / "no.npz")],
              f"--table {tmp_path / 'no.npz'}: no such file")
    _one_line(capfd, ["distill", "--run-dir", str(run), "--checkpoint", str(tmp_path / "no.pt")],
              f"--checkpoint {tmp_path / 'no.pt'} does not exist")
    _one_line(capfd, ["distill", "--run-dir", str(run), "--checkpoint", str(garbage)], str(garbage), "not a torch")
    _one_line(capfd, ["distill", "--run-dir", str(run), "--checkpoint", str(tmp_path)], str(tmp_path))
    assert not run.exists()  # nothing was started, not even its directory
    _one_line(capfd, ["distill", "--run-dir", f"{UNWRITABLE}/run"], f"--run-dir {UNWRITABLE}/run: cannot write")


def test_plot_missing_inputs_and_bad_paths(capfd, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # --out's default, figures/, must not appear for a refused command
    _one_line(capfd, ["plot"], "plot needs --run DIR, --episode NPZ or --checkpoint PATH")
    _one_line(capfd, ["plot", "--run", str(tmp_path / "none")], f"--run {tmp_path / 'none'}", "no metrics.jsonl")
    _one_line(capfd, ["plot", "--episode", str(tmp_path / "e.npz")], f"--episode {tmp_path / 'e.npz'}: no such file")
    _one_line(capfd, ["plot", "--checkpoint", str(tmp_path / "no.pt")], f"--checkpoint {tmp_path / 'no.pt'}")
    _one_line(capfd, ["plot", "--checkpoint", SHIPPED, "--out", f"{UNWRITABLE}/figs"],
              f"--out {UNWRITABLE}/figs: cannot write")
    _one_line(capfd, ["plot", "--checkpoint", SHIPPED, "--level", "hard"], "--level", "'hard'")
    _one_line(capfd, ["plot", "--checkpoint", SHIPPED, "--robustness", "--cell-episodes", "0"],
              "--cell-episodes must be >= 1, got 0")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "metrics.jsonl").write_text("")
    _one_line(capfd, ["plot", "--run", str(tmp_path / "run"), "--robustness"], "--robustness needs --checkpoint")
    assert not (tmp_path / "figures").exists()


def test_export_bad_checkpoint_and_unwritable_out(capfd, tmp_path, garbage):
    _one_line(capfd, ["export", "--checkpoint", str(garbage), "--out", str(tmp_path / "x" / "y")], str(garbage))
    assert not (tmp_path / "x").exists()  # the directories made to probe --out are gone again
    _one_line(capfd, ["export", "--checkpoint", str(tmp_path / "no.pt")], f"--checkpoint {tmp_path / 'no.pt'}")
    _one_line(capfd, ["export", "--checkpoint", SHIPPED, "--out", f"{UNWRITABLE}/export"],
              f"--out {UNWRITABLE}/export: cannot write")
    (tmp_path / "file").write_text("")
    _one_line(capfd, ["export", "--checkpoint", SHIPPED, "--out", str(tmp_path / "file")],
              f"--out {tmp_path / 'file'}: cannot write")


@pytest.mark.parametrize(("argv", "needle"), [
    (["--envs", "0"], "--envs must be >= 1, got 0"),
    (["--envs", "64", "-1"], "--envs must be >= 1, got -1"),
    (["--envs", "4", "--repeats", "0"], "--repeats must be >= 1, got 0"),
    (["--envs", "4", "--steps", "-5"], "--steps must be >= 0, got -5"),
    (["--envs", "4", "--json", f"{UNWRITABLE}/b.json"], f"--json {UNWRITABLE}/b.json: cannot write"),
    (["--envs", "4", "--backend", "rollout", "--json", f"{UNWRITABLE}/b.json"], f"--json {UNWRITABLE}/b.json"),
    (["--envs", "0", "--backend", "rollout"], "--envs must be >= 1, got 0"),
])
def test_bench_bad_envs_and_unwritable_json(capfd, argv, needle):
    _one_line(capfd, ["bench", *argv], needle)


def test_play_to_proc_is_one_line_naming_the_path(capfd, tmp_path):
    """os.access says yes to /proc as root; only creating the file there tells the truth (and the encoder, late)."""
    _one_line(capfd, ["play", "--checkpoint", SHIPPED, "--out", "/proc/x.mp4"], "--out /proc/x.mp4: cannot write (")
    _one_line(capfd, ["play", "--checkpoint", SHIPPED, "--out", f"{UNWRITABLE}/x.mp4"], f"--out {UNWRITABLE}/x.mp4")
    _one_line(capfd, ["play", "--checkpoint", SHIPPED, "--out", str(tmp_path)], f"--out {tmp_path}: cannot write")
    _one_line(capfd, ["play", "--checkpoint", SHIPPED, "--episodes", "0"], "--episodes must be >= 1, got 0")
    _one_line(capfd, ["play", "--checkpoint", str(tmp_path / "no.pt")], f"--checkpoint {tmp_path / 'no.pt'}")
    assert list(tmp_path.iterdir()) == []  # the probe file is gone again


def test_eval_unwritable_json_before_any_episode(capfd):
    _one_line(capfd, ["eval", "--checkpoint", SHIPPED, "--json", "/proc/eval.json"], "--json /proc/eval.json")
    _one_line(capfd, ["eval", "--checkpoint", SHIPPED, "--episodes", "0"], "--episodes must be >= 1, got 0")
