"""Soak run of training: memory growth, throughput drift and what a kill -9 loses (prints figures; not a test).

    python benchmarks/soak.py --minutes 30 --num-envs 64 --run-dir runs/soak --json benchmarks/results/soak.json

Runs `astrostab train` in a subprocess for --minutes, sampling its RSS (psutil) and the iterations it has logged
(metrics.jsonl). At a random moment (between 25 % and 75 % of the run, once a checkpoint exists) it sends
SIGKILL, compares the iterations logged with the iterations the newest checkpoint covers, resumes with
`astrostab train --resume` and continues until the time is up. Three figures:

  rss_growth_mb_per_1000_iterations  slope of a least-squares line of RSS over iteration, x 1000 (one slope for
                                     the run, one intercept per process, so the resumed process's fresh heap
                                     is not counted as growth); the first iteration of each process is warm-up
  throughput_drift_pct               env steps/s (from collect_s + learn_s of each metrics row) of the last
                                     quarter of the iterations against the first quarter, in %
  logs_lost_after_kill               metrics rows logged before the kill that no checkpoint covered (the resumed
                                     run drops and redoes them), in log intervals: one row per iteration

It also checks that the final metrics.jsonl holds every iteration exactly once.

--from-run DIR starts the soak from a copy of a finished run (its config, newest checkpoint and metrics) and
resumes it, so the workload is the trained policy's steady state: a fresh run changes what it simulates as it
learns (episode lengths, wall contacts, each worth up to 2x in physics cost, benchmarks/README.md), which
shows up as throughput drift without anything in the process degrading. Only the iterations the soak itself
ran enter the three figures.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil


def _train_command() -> list[str]:
    script = Path(sys.executable).with_name("astrostab")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "astrostab.cli"]


def _iterations(metrics: Path) -> list[int]:
    """Iterations of the complete rows of metrics.jsonl (a last line torn by a kill is ignored)."""
    if not metrics.is_file():
        return []
    out = []
    for line in metrics.read_text().splitlines(keepends=True):
        if line.endswith("\n"):
            with contextlib.suppress(ValueError, KeyError, TypeError):
                out.append(int(json.loads(line)["iteration"]))
    return out


def _stop(proc: subprocess.Popen, sig: int) -> None:
    if proc.poll() is None:
        os.kill(proc.pid, sig)
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _cpu_jiffies() -> tuple[int, int] | None:
    """(steal, total) jiffies of all CPUs from /proc/stat (Linux), or None: steal is time the hypervisor gave
    this VM's CPUs to someone else, which slows a run without anything in it changing."""
    try:
        fields = [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    except (OSError, ValueError, IndexError):
        return None
    return (fields[7] if len(fields) > 7 else 0), sum(fields[:8])


def _steal_pct(samples: list[dict], first: int, last: int) -> float | None:
    """Steal time in % of all CPU time between the samples taken while iterations first..last were logged."""
    use = [x for x in samples if first <= x["iteration"] <= last and x.get("jiffies")]
    if len(use) < 2:
        return None
    (s0, t0), (s1, t1) = use[0]["jiffies"], use[-1]["jiffies"]
    return 100.0 * (s1 - s0) / (t1 - t0) if t1 > t0 else None


def _rss_slope(samples: list[dict], valid_after: dict[int, int]) -> float | None:
    """MB per 1000 iterations: RSS = slope * iteration + intercept[process], least squares over the samples
    taken after iteration `valid_after[process]` was logged (warm-up, and a resumed run redoing lost rows)."""
    use = [s for s in samples if s["segment"] in valid_after and s["iteration"] > valid_after[s["segment"]]]
    if len({s["iteration"] for s in use}) < 2:
        return None
    segments = sorted({s["segment"] for s in use})
    a = np.array([[s["iteration"]] + [float(s["segment"] == g) for g in segments] for s in use])
    coef, *_ = np.linalg.lstsq(a, np.array([s["rss_mb"] for s in use]), rcond=None)
    return float(coef[0] * 1000.0)


def _rows(metrics: Path, start: int) -> list[dict]:
    """Metrics rows of the iterations the soak ran (from `start` on)."""
    rows = [json.loads(line) for line in metrics.read_text().splitlines() if line.strip()]
    return [r for r in rows if r["iteration"] >= start]


def _throughput_drift(metrics: Path, steps_per_iteration: int, start: int = 0):
    rows = _rows(metrics, start)
    times = [r["collect_s"] + r["learn_s"] for r in rows]
    q = len(times) // 4
    if q < 1:
        return None, None, None
    first = steps_per_iteration * q / sum(times[:q])
    last = steps_per_iteration * q / sum(times[-q:])
    return first, last, 100.0 * (last / first - 1.0)


def _split_drift(metrics: Path, start: int = 0) -> dict[str, float | None]:
    """Drift of the collection and of the PPO update separately (last vs first quarter of mean seconds), in %:
    which half of an iteration moved, and the mean episode length of both quarters (a policy that ends
    its episodes sooner resets more, which moves the collection time without anything degrading)."""
    rows = _rows(metrics, start)
    q = len(rows) // 4
    if q < 1:
        return {}

    def mean(key: str, part: list[dict]) -> float:
        vals = [r[key] for r in part if r.get(key) is not None]
        return float(np.mean(vals)) if vals else float("nan")

    first, last = rows[:q], rows[-q:]
    return {
        "collect_s_first_last": [mean("collect_s", first), mean("collect_s", last)],
        "learn_s_first_last": [mean("learn_s", first), mean("learn_s", last)],
        "episode_length_first_last": [mean("mean_episode_length", first), mean("mean_episode_length", last)],
    }


def _quarter_steal(samples: list[dict], logged: list[int]) -> list[float | None]:
    """Hypervisor steal time (% of CPU time) while the first and the last quarter of the iterations ran."""
    its = sorted(set(logged))
    q = len(its) // 4
    if q < 1:
        return [None, None]
    return [_steal_pct(samples, its[0], its[q - 1]), _steal_pct(samples, its[-q], its[-1])]


def _copy_run(source: Path, run_dir: Path) -> int:
    """Copy the config, newest checkpoint and metrics of `source` into `run_dir`; the next iteration to run."""
    from astrostab.train.checkpoint import latest_checkpoint

    if not (source / "config.json").is_file():
        raise SystemExit(f"--from-run {source}: no config.json in that run directory")
    path, payload = latest_checkpoint(source)
    for name in ("config.json", "metrics.jsonl", path.name):
        shutil.copy2(source / name, run_dir / name)
    return int(payload["iter"])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=30.0, help="total soak duration (default 30)")
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--run-dir", default=None, help="a new directory (default runs/soak_<time>)")
    p.add_argument("--json", default=None, metavar="OUT", help="write the figures here (default RUN_DIR/soak.json)")
    p.add_argument("--preset", choices=["cpu", "paper"], default="cpu")
    p.add_argument("--seed", type=int, default=42)
    p.add_argument("--save-interval", type=int, default=None, help="checkpoint interval (default: the preset's)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="passed on to astrostab train")
    p.add_argument("--sample-s", type=float, default=1.0, help="RSS / metrics sampling period")
    p.add_argument("--kill-seed", type=int, default=None, help="seed of the random kill moment")
    p.add_argument("--from-run", default=None, metavar="DIR",
                   help="start from a copy of this finished run and resume it (a steady-state workload)")
    args = p.parse_args(argv)

    run_dir = Path(args.run_dir or f"runs/soak_{time.strftime('%Y%m%d-%H%M%S')}")
    if run_dir.exists() and any(run_dir.iterdir()):
        p.error(f"--run-dir {run_dir} is not empty; the soak needs a fresh run")
    run_dir.mkdir(parents=True, exist_ok=True)
    out_json = Path(args.json) if args.json else run_dir / "soak.json"
    metrics = run_dir / "metrics.jsonl"
    cmd = _train_command()
    first_cmd = [*cmd, "train", "--preset", args.preset, "--num-envs", str(args.num_envs), "--seed", str(args.seed),
                 "--iterations", "10000000", "--run-dir", str(run_dir)]
    if args.save_interval is not None:
        first_cmd += ["--set", f"runner.save_interval={args.save_interval}"]
    for item in args.set:
        first_cmd += ["--set", item]
    resume_cmd = [*cmd, "train", "--resume", str(run_dir)]
    start = 0
    if args.from_run:
        start = _copy_run(Path(args.from_run), run_dir)
        first_cmd = [*resume_cmd, "--iterations", "10000000", *(x for item in args.set for x in ("--set", item))]

    duration = args.minutes * 60.0
    kill_frac = random.Random(args.kill_seed).uniform(0.25, 0.75)
    t0 = time.monotonic()
    deadline, kill_at = t0 + duration, t0 + kill_frac * duration
    samples: list[dict] = []
    valid_after: dict[int, int] = {}
    kill: dict | None = None
    log = open(run_dir / "soak_train.log", "ab")  # noqa: SIM115 (kept open across both processes)
    proc = subprocess.Popen(first_cmd, stdout=log, stderr=subprocess.STDOUT)
    segment = 0
    num_envs = args.num_envs
    if args.from_run:
        num_envs = json.loads((run_dir / "config.json").read_text())["runner"]["num_envs"]
    print(f"soak: {args.minutes:g} min, {num_envs} envs, run {run_dir}; kill -9 planned at "
          f"{kill_frac * duration:.0f} s", flush=True)
    try:
        while time.monotonic() < deadline:
            time.sleep(args.sample_s)
            if proc.poll() is not None:
                log_path = run_dir / "soak_train.log"
                print(f"soak: training exited with {proc.returncode}; see {log_path}", file=sys.stderr)
                return 1
            try:
                rss = psutil.Process(proc.pid).memory_info().rss / 2**20
            except psutil.NoSuchProcess:
                continue
            logged = [i for i in _iterations(metrics) if i >= start]
            if logged and segment == 0:
                valid_after.setdefault(0, logged[-1])  # the first row seen: warm-up
            if logged:
                samples.append({"segment": segment, "t_s": round(time.monotonic() - t0, 2), "rss_mb": rss,
                                "iteration": logged[-1], "jiffies": _cpu_jiffies()})
            if kill is None and time.monotonic() >= kill_at and any(run_dir.glob("model_*.pt")):
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait()
                from astrostab.train.checkpoint import latest_checkpoint

                logged = _iterations(metrics)
                path, payload = latest_checkpoint(run_dir)
                covered = int(payload["iter"])  # the next iteration to run; rows before it are kept
                kill = {
                    "t_s": round(time.monotonic() - t0, 1),
                    "last_logged_iteration": logged[-1] if logged else None,
                    "checkpoint": path.name,
                    "checkpoint_next_iteration": covered,
                    "logs_lost": sum(1 for i in logged if i >= covered),
                }
                print(f"soak: kill -9 at {kill['t_s']} s: logged up to iteration {kill['last_logged_iteration']}, "
                      f"{path.name} resumes at {covered}; resuming", flush=True)
                segment += 1
                # the resumed process first truncates and redoes the lost rows; then one more iteration of warm-up
                valid_after[segment] = max(kill["last_logged_iteration"] or 0, covered)
                proc = subprocess.Popen(resume_cmd, stdout=log, stderr=subprocess.STDOUT)
    finally:
        _stop(proc, signal.SIGTERM)
        log.close()

    logged = [i for i in _iterations(metrics) if i >= start]
    repeats = len(logged) - len(set(logged))
    gaps = (max(logged) - min(logged) + 1 - len(set(logged))) if logged else 0
    cfg = json.loads((run_dir / "config.json").read_text())
    steps = cfg["runner"]["num_envs"] * cfg["runner"]["num_steps_per_env"]
    first_sps, last_sps, drift = _throughput_drift(metrics, steps, start) if logged else (None, None, None)
    result = {
        "rss_growth_mb_per_1000_iterations": _rss_slope(samples, valid_after),
        "throughput_drift_pct": drift,
        "logs_lost_after_kill": None if kill is None else kill["logs_lost"],
        "minutes": args.minutes,
        "num_envs": cfg["runner"]["num_envs"],
        "iterations_logged": len(logged),
        "iterations_repeated": repeats,
        "iterations_missing": gaps,
        "first_quarter_steps_per_s": first_sps,
        "last_quarter_steps_per_s": last_sps,
        "rss_mb_first": samples[0]["rss_mb"] if samples else None,
        "rss_mb_last": samples[-1]["rss_mb"] if samples else None,
        "rss_samples": len(samples),
        "rss_trace": [[s["t_s"], s["segment"], s["iteration"], round(s["rss_mb"], 1)]
                      for s in samples[:: max(1, len(samples) // 200)]],
        "split": _split_drift(metrics, start) if logged else {},
        "steal_pct_first_last_quarter": _quarter_steal(samples, logged),
        "from_run": args.from_run,
        "first_iteration": start,
        "kill": kill,
        "run_dir": str(run_dir),
    }

    def fmt(v, spec):
        return "n/a" if v is None else format(v, spec)

    print(f"RSS growth per 1000 iterations: {fmt(result['rss_growth_mb_per_1000_iterations'], '+.1f')} MB")
    print(f"throughput drift (last vs first quarter): {fmt(drift, '+.1f')} %")
    print(f"logs lost after the kill: {fmt(result['logs_lost_after_kill'], 'd')} log intervals")
    steal = result["steal_pct_first_last_quarter"]
    print(f"hypervisor steal time, first / last quarter: {fmt(steal[0], '.1f')} / {fmt(steal[1], '.1f')} %")
    print(f"({len(logged)} iterations logged, {repeats} repeated, {gaps} missing; "
          f"{fmt(first_sps, '.0f')} -> {fmt(last_sps, '.0f')} env steps/s)")
    out_json.parent.mkdir(parents=True, exist_ok=True)
    out_json.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out_json}")
    return 0 if kill is not None and repeats == 0 and gaps == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
