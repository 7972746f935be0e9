"""astrostab: train, evaluate, play, export and benchmark attitude-stabilization policies of a robot astronaut."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

# headless rendering unless the user chose a backend; set before astrostab.tasks loads mujoco, which picks it then
os.environ.setdefault("MUJOCO_GL", "egl")

from astrostab.config import ConfigError
from astrostab.tasks import DEFAULT_TASK, TASKS, get_task
from astrostab.tasks import check as tasks_check
from astrostab.train.checkpoint import CheckpointError


def _checkpoint(path: str) -> Path:
    """A checkpoint file, or a run directory's newest valid checkpoint."""
    p = Path(path)
    if p.is_dir():
        from astrostab.teacher import STUDENT_FILE, current_student
        from astrostab.train.checkpoint import checkpoints_in, latest_checkpoint

        if not (p / "model_latest.pt").is_file() and not checkpoints_in(p):
            if (p / STUDENT_FILE).is_file():  # `astrostab distill`'s directory: the student alone
                return p / STUDENT_FILE
            raise FileNotFoundError(f"--checkpoint {p}: a directory without checkpoints (model_*.pt)")
        found, payload = latest_checkpoint(p)
        return current_student(p, payload["iter"]) or found  # a student of the last PPO iteration is the policy
    if not p.is_file():
        raise FileNotFoundError(f"--checkpoint {p} does not exist (neither a checkpoint file nor a run directory)")
    return p


def _missing_dirs(path: Path) -> list[Path]:
    """`path` and those of its ancestors that do not exist yet, deepest first."""
    missing = []
    while not path.exists() and path != path.parent:
        missing.append(path)
        path = path.parent
    return missing


def _probe(target: Path, flag: str, shown: Path, write) -> None:
    """Run `write()`, which really creates a file at or in `target`; a failure becomes one line naming `flag`.

    Directories made for the probe are removed again, so a command refused later leaves nothing behind.
    """
    import contextlib

    made = _missing_dirs(target)
    try:
        target.mkdir(parents=True, exist_ok=True)
        write()
    except OSError as e:
        raise OSError(f"{flag} {shown}: cannot write ({e.strerror or e})") from None
    finally:
        for directory in made:
            with contextlib.suppress(OSError):  # not empty: something else writes there now
                directory.rmdir()


def _writable_file(path: str | Path, flag: str) -> Path:
    """`path` once a file was really opened for writing there (os.access trusts directories that refuse files)."""
    out = Path(path)

    def write() -> None:
        if out.exists():
            with open(out, "ab"):  # opened, not changed
                pass
        else:
            with open(out, "xb"):
                pass
            out.unlink()

    _probe(out.parent, flag, out, write)
    return out


def _writable_dir(path: str | Path, flag: str) -> Path:
    """`path` once a file was really created (and removed) in it, before any work that would write there."""
    import tempfile

    out = Path(path)

    def write() -> None:
        with tempfile.NamedTemporaryFile(dir=out, prefix=".astrostab-probe-"):
            pass

    _probe(out, flag, out, write)
    return out


def _replacing(*paths: str | Path | None) -> None:
    """One rule for every command: an existing output is replaced, never silently (`replacing PATH` first)."""
    for path in paths:
        if path is not None and Path(path).is_file():
            print(f"replacing {path}", flush=True)


def _at_least(value: int, flag: str, low: int = 1) -> int:
    """`value` if it is >= `low`; a one-line ValueError naming the flag otherwise."""
    if value < low:
        raise ValueError(f"{flag} must be >= {low}, got {value}")
    return value


def _shipped(task: str) -> Path:
    from astrostab.robot import ASSETS

    rel = get_task(task).shipped_policy
    return ASSETS / rel if rel else ASSETS / "policies" / f"{task}.pt"


def _cmd_model(args: argparse.Namespace) -> int:
    from astrostab.robot import export_xml

    _writable_file(args.export, "--export")
    _replacing(args.export)
    path = export_xml(args.export)
    print(f"wrote {path}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    """Evaluate the shipped policy with the paper's protocol beside the zero policy; write Figure 3 and an MP4
    of the same forward run (the seed's episode 0), both labelled with task, seed and episode."""
    _at_least(args.episodes, "--episodes")
    checkpoint = _checkpoint(args.checkpoint) if args.checkpoint else _shipped(args.task)
    if args.random or not checkpoint.is_file():
        if not args.random:
            print(f"no shipped policy at {checkpoint}: running the random-action rollout instead")
        return _random_rollout(args)
    from astrostab.eval import figures
    from astrostab.eval.protocol import evaluate, make_eval_env, table3, write_json
    from astrostab.eval.video import render_episode
    from astrostab.train.policy import load_policy

    out = Path(args.out)
    level = _parse_level(args.level)
    actor, cfg, payload = load_policy(checkpoint)
    reached = int(payload["env_state"]["curriculum"]["max_level_reached"])
    print(f"policy {checkpoint} (curriculum level reached in training: {reached})")
    _replacing(*(out / name for name in ("eval_trained.json", "eval_zero.json", "figure3.png", "episode.mp4")))
    common = {"seeds": (args.seed,), "episodes": args.episodes, "level": level, "max_level_reached": reached}
    trained = evaluate(cfg, actor, record_dir=out / "episodes", **common)
    zero = evaluate(cfg, None, **common)
    write_json(trained, out / "eval_trained.json")
    write_json(zero, out / "eval_zero.json")
    final = " (final level)" if trained["final_level"] else ""
    print(f"level {trained['level']}{final}, {args.episodes} deterministic forward runs, seed {args.seed}:")
    print(table3([trained, zero], paper=True))
    print("(zero: the do-nothing policy, action 0 = the open-loop brace; paper: Table 3, at its highest level)")
    print(f"wrote {out / 'eval_trained.json'} (trained policy)")
    print(f"wrote {out / 'eval_zero.json'} (zero policy)")
    recorded, n = out / "episodes" / f"seed_{args.seed}", args.episodes
    names = "episode_000.npz" + (f" to episode_{n - 1:03d}.npz" if n > 1 else "")
    print(f"wrote {recorded}/ ({n} recorded episode{'s' if n > 1 else ''} of the trained policy: {names})")
    run = f"{cfg.task}, seed {args.seed}"  # figure and video show the same run: the seed's episode 0
    figure = figures.figure3(recorded / "episode_000.npz", out / "figure3.png", trained["thresholds"],
                             label=f"{run}, episode 0")
    print(f"wrote {figure} (Figure 3: {run}, episode 0)")
    env = make_eval_env(cfg, args.seed, level, reached)  # as evaluate makes it: it stands at episode 0's start
    try:
        video = render_episode(env, actor, out / "episode.mp4", seed=None, fast=True, label=run)
    finally:
        env.close()
    print(f"wrote {video} (video: {run}, episode 0)")
    return 0


def _random_rollout(args: argparse.Namespace) -> int:
    """Random-action rollout of a few envs; prints episode ends by reason and mean speeds."""
    import torch

    from astrostab import make_env

    env = make_env(args.task, num_envs=args.num_envs, seed=args.seed)
    gen = torch.Generator().manual_seed(args.seed)
    lin = ang = att = 0.0
    for _ in range(args.steps):
        actions = torch.randn(env.num_envs, env.num_actions, generator=gen).mul_(args.action_std).clamp_(-1, 1)
        env.step(actions)
        lin += float(env.state.lin_speed.mean())
        ang += float(env.state.ang_speed.mean())
        att += float(env.state.attitude_error.mean())
    n = args.steps
    print(f"random actions (std {args.action_std}) on {env.num_envs} envs for {n} policy steps ({n * env.dt:.1f} s):")
    print(f"  mean |v| {lin / n:.3f} m/s, mean |w| {ang / n:.3f} rad/s, mean attitude error {att / n * 57.2958:.1f}°")
    print("  episode ends by reason: " + ", ".join(f"{k} {v}" for k, v in env.termination_counts.items()))
    env.close()
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    """rsl_rl PPO training of a task with its preset (or a saved config) and overrides."""
    import json

    from astrostab.config import apply_overrides
    from astrostab.train.config import load_train_cfg
    from astrostab.train.runner import train

    filled: list[str] = []
    if args.resume:
        run_dir = Path(args.resume)
        cfg_file = run_dir / "config.json"
        if not cfg_file.is_file():
            raise FileNotFoundError(f"--resume {run_dir}: no config.json in that run directory")
        cfg = load_train_cfg(json.loads(cfg_file.read_text()), filled)
    elif args.config:
        cfg_file = Path(args.config)
        if not cfg_file.is_file():
            raise FileNotFoundError(f"--config {cfg_file}: no such file")
        try:
            cfg = load_train_cfg(json.loads(cfg_file.read_text()), filled)
        except json.JSONDecodeError as e:
            raise ValueError(f"--config {cfg_file}: not JSON ({e.msg} at line {e.lineno})") from None
    else:
        cfg = get_task(args.task).train_cfg(args.preset)
    if filled:  # a run started by an older astrostab: new keys take their (off) defaults
        print(f"note: {cfg_file} predates keys {filled}; using their defaults", flush=True)
    overrides = list(args.set)
    flags = (("num_envs", "runner.num_envs"), ("iterations", "runner.max_iterations"), ("seed", "runner.seed"),
             ("backend", "env.sim.backend"), ("device", "runner.device"))
    for flag, key in flags:
        if getattr(args, flag) is not None:
            overrides.append(f"{key}={getattr(args, flag)}")
    if not args.resume:
        overrides += _teacher_scale(cfg, args, overrides)
    budget = (cfg.runner.num_envs, cfg.runner.max_iterations)  # the preset's (or saved config's) own
    cfg = apply_overrides(cfg, overrides)
    tasks_check(cfg)
    if not args.resume:
        preset = args.preset or ("config" if args.config else get_task(cfg.task).default_preset)
        size = (cfg.runner.num_envs, cfg.runner.max_iterations)
        suffix = "" if size == budget else f"_{size[0]}x{size[1]}"  # a smoke run gets a folder of its own
        run_dir = Path(args.run_dir or f"runs/{cfg.task}_{preset}_{cfg.runner.seed}{suffix}")
    if args.video_every < 0:
        raise ValueError(f"--video-every must be >= 0, got {args.video_every}")
    from astrostab.eval.video import record_training_video

    train(cfg, run_dir, resume=bool(args.resume), verbose=args.verbose, video_every=args.video_every,
          logger=args.logger, video=record_training_video, stage=args.stage)
    return 0


def _teacher_scale(cfg, args: argparse.Namespace, overrides: list[str]) -> list[str]:
    """`teacher.scale=s` where --num-envs / --iterations ask for s < 1 of the preset's PPO budget (envs x
    iterations), so that the stage shrinks with the run; nothing where teacher.scale is set by hand."""
    if not cfg.teacher.enabled or any(o.split("=", 1)[0].strip() == "teacher.scale" for o in overrides):
        return []
    r = cfg.runner
    envs = r.num_envs if args.num_envs is None else args.num_envs
    iters = r.max_iterations if args.iterations is None else args.iterations
    share = envs * iters / (r.num_envs * r.max_iterations)
    if not 0 < share < 1:
        return []
    print(f"note: {envs} envs x {iters} iterations is {share:.3g} of the preset's PPO budget: the teacher stage "
          f"runs at that scale too (teacher.scale={share:.3g}; --set teacher.scale=1 for the full stage)", flush=True)
    return [f"teacher.scale={share:.3g}"]


def _cmd_distill(args: argparse.Namespace) -> int:
    """The teacher stage alone, from a trained policy: tilt-table search (or a saved table), DAgger, a student."""
    import shutil

    from astrostab.config import apply_overrides
    from astrostab.teacher import STUDENT_FILE, TABLE_FILE, run_stage
    from astrostab.train.policy import load_policy

    table = Path(args.table) if args.table else None
    if table is not None and not table.is_file():
        raise FileNotFoundError(f"--table {table}: no such file")
    run_dir = _writable_dir(args.run_dir, "--run-dir")
    if args.checkpoint and Path(args.checkpoint).is_dir():  # a run: start from its PPO actor, not its student
        from astrostab.train.checkpoint import latest_checkpoint

        checkpoint, _ = latest_checkpoint(args.checkpoint)
    else:
        checkpoint = _checkpoint(args.checkpoint) if args.checkpoint else _shipped(args.task)
    _, cfg, payload = load_policy(checkpoint)
    cfg = apply_overrides(cfg, ["teacher.enabled=true", *args.set])
    tasks_check(cfg)  # the task refuses a teacher it cannot run
    run_dir.mkdir(parents=True, exist_ok=True)
    copy_table = table is not None and table.resolve() != (run_dir / TABLE_FILE).resolve()
    _replacing(run_dir / TABLE_FILE if copy_table else None, run_dir / STUDENT_FILE)
    if copy_table:
        shutil.copyfile(table, run_dir / TABLE_FILE)
    run_stage(cfg, run_dir, payload, log=lambda m: print(m, flush=True))
    return 0


def _cmd_config(args: argparse.Namespace) -> int:
    """Every config key of a task's preset: value, allowed range and meaning."""
    from astrostab.config import describe

    cfg = get_task(args.task).train_cfg(args.preset)
    rows = describe(cfg)
    width = max(len(k) for k, *_ in rows)
    print(f"# task {cfg.task}, preset {args.preset or get_task(args.task).default_preset}")
    for key, value, allowed, doc in rows:
        shown = list(value) if isinstance(value, tuple) else value
        print(f"{key:<{width}}  {shown!s:<22} {allowed:<24} {doc}")
    return 0


def _backend_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", choices=["rollout", "warp"], default=None,
                   help="override env.sim.backend: rollout (native MuJoCo, CPU threads) or warp (MuJoCo Warp) "
                        "(default: the config's, rollout)")
    p.add_argument("--device", default=None,
                   help="override runner.device: cpu, cuda or cuda:N (cuda needs warp) (default: the config's, cpu)")


def _parse_level(text: str) -> int | str:
    if text in ("final", "max-reached"):
        return text
    try:
        level = int(text)
    except ValueError:
        raise ValueError(f"--level must be 'final', 'max-reached' or an integer >= 1, got {text!r}") from None
    if level < 1:
        raise ValueError(f"--level must be >= 1, got {level}")
    return level


def _cmd_eval(args: argparse.Namespace) -> int:
    """The paper's protocol: 50 deterministic forward runs in one env per seed (Table 3)."""
    from astrostab.eval.protocol import evaluate, table3, write_json
    from astrostab.train.policy import load_policy

    _at_least(args.episodes, "--episodes")
    level = _parse_level(args.level)
    checkpoint = _checkpoint(args.checkpoint)
    if args.json:
        _writable_file(args.json, "--json")
    if args.record:
        _writable_dir(args.record, "--record")
        for seed in args.seeds:  # one line per seed, not one per episode
            old = sorted((Path(args.record) / f"seed_{seed}").glob("*episode_*.npz"))
            if old:
                print(f"replacing the episodes in {old[0].parent} ({len(old)} recorded there)", flush=True)
    _replacing(args.json)
    actor, cfg, payload = load_policy(checkpoint)
    reached = int(payload["env_state"]["curriculum"]["max_level_reached"])
    result = evaluate(
        cfg,
        actor if args.policy == "trained" else None,
        seeds=tuple(args.seeds),
        episodes=args.episodes,
        level=level,
        max_level_reached=reached,
        record_dir=args.record,
    )
    final = " (final)" if result["final_level"] else ""
    print(f"level {result['level']}{final}, {args.episodes} episodes per seed, policy {result['policy']}")
    print(table3([result]))
    if args.json:
        write_json(result, args.json)
        print(f"wrote {args.json}")
    return 0


def _cmd_robustness(args: argparse.Namespace) -> int:
    """The perturbation suite: named model errors at the final level, the policy beside the do-nothing policy."""
    from astrostab.eval import robustness as rb
    from astrostab.eval.protocol import write_json
    from astrostab.teacher.stage import _hms
    from astrostab.train.policy import load_policy

    _at_least(args.episodes, "--episodes")
    known = {c.name: c for c in (*rb.SUITE, *rb.sweep_conditions())}
    names = args.conditions or [c.name for c in rb.SUITE]
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"--conditions: unknown {unknown}; known: {sorted(known)}")
    conditions = [known[n] for n in names]
    if args.sweep:
        conditions += [c for c in rb.sweep_conditions() if c.name not in names]
    checkpoint = _checkpoint(args.checkpoint)
    if args.json:
        _writable_file(args.json, "--json")
    if args.sweep:
        _writable_file(args.sweep, "--sweep")
    if args.record:
        _writable_dir(args.record, "--record")
    actor, cfg, _ = load_policy(checkpoint)
    dt = cfg.env.sim.timestep_s * cfg.env.sim.substeps
    for c in conditions:  # every condition's config is checked before the first episode runs
        rb.condition_cfg(cfg, c, dt)
    runs = len(conditions) * 2 * len(args.seeds)
    bound = rb.estimate_s(cfg, args.episodes) * runs
    print(f"robustness ({cfg.task}, final level): {len(conditions)} conditions x 2 policies (trained, do-nothing) x "
          f"{len(args.seeds)} seeds x {args.episodes} episodes = {runs * args.episodes} episodes in {runs} batched "
          f"runs, <= {_hms(bound)}", flush=True)
    _replacing(args.json, args.sweep)
    result = rb.run_suite(cfg, actor, conditions, tuple(args.seeds), args.episodes,
                          Path(args.record) if args.record else None, log=lambda m: print(m, flush=True))
    result["checkpoint"] = str(checkpoint)
    print(rb.table(result))
    if args.json:
        write_json(result, args.json)
        print(f"wrote {args.json}")
    if args.sweep:
        print(f"wrote {rb.sweep_plot(result, Path(args.sweep))}")
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    """Figure 2 from a run's metrics, Figure 3 from one recorded forward run, and a robustness map."""
    if not (args.run or args.episode or args.checkpoint):
        raise ValueError("plot needs --run DIR, --episode NPZ or --checkpoint PATH")
    if args.episode and args.checkpoint:
        raise ValueError("--episode and --checkpoint both draw figure3.png: give one of them")
    if args.robustness and not args.checkpoint:
        raise ValueError("--robustness needs --checkpoint PATH (the policy whose map it draws)")
    metrics = Path(args.run) / "metrics.jsonl" if args.run else None
    if metrics is not None and not metrics.is_file():
        raise FileNotFoundError(f"--run {args.run}: no metrics.jsonl in that run directory")
    if args.episode and not Path(args.episode).is_file():
        raise FileNotFoundError(f"--episode {args.episode}: no such file")
    checkpoint = _checkpoint(args.checkpoint) if args.checkpoint else None
    level = _parse_level(args.level)
    if args.robustness:
        _at_least(args.cell_episodes, "--cell-episodes")
        if not (args.speeds and args.tilts):
            raise ValueError("--speeds and --tilts need at least one value each")
    out = _writable_dir(args.out, "--out")
    figure2, figure3, robustness = out / "figure2.png", out / "figure3.png", out / "robustness_map.png"
    _replacing(figure2 if args.run else None, figure3, robustness if args.robustness else None)

    from astrostab.eval import figures

    if metrics is not None:
        print(f"wrote {figures.figure2(metrics, figure2)}")
    if args.episode:
        print(f"wrote {figures.figure3(Path(args.episode), figure3)}")
    if checkpoint is not None:
        import tempfile
        import time

        from astrostab.bench import duration
        from astrostab.eval.protocol import evaluate
        from astrostab.train.policy import load_policy

        actor, cfg, payload = load_policy(checkpoint)
        reached = int(payload["env_state"]["curriculum"]["max_level_reached"])
        with tempfile.TemporaryDirectory() as tmp:
            res = evaluate(cfg, actor, seeds=(42,), episodes=1, level=level, max_level_reached=reached, record_dir=tmp)
            npz = Path(tmp) / "seed_42" / "episode_000.npz"
            print(f"wrote {figures.figure3(npz, figure3, res['thresholds'])}")
        if args.robustness:
            cells = len(args.speeds) * len(args.tilts)
            estimate = figures.robustness_estimate_s(cells, args.cell_episodes)
            print(f"robustness map: {len(args.speeds)} speeds x {len(args.tilts)} tilts x {args.cell_episodes} "
                  f"episodes = {cells * args.cell_episodes} episodes at the final level "
                  f"(about {duration(estimate)})", flush=True)
            t0 = time.perf_counter()

            def progress(done: int, total: int, speed: float, tilt: float, success: float) -> None:
                if done % len(args.tilts) and done != total:  # one line per speed
                    return
                elapsed = time.perf_counter() - t0
                left = elapsed / done * (total - done)
                print(f"  speed {speed:g} m/s done: {done}/{total} cells, {done * args.cell_episodes} episodes, "
                      f"{duration(elapsed)} elapsed, about {duration(left)} left", flush=True)

            grid = figures.robustness_grid(cfg, actor, args.speeds, args.tilts, episodes_per_cell=args.cell_episodes,
                                           seed=42, progress=progress)
            print(f"wrote {figures.robustness_map(grid, robustness)}")
    return 0


def _cmd_play(args: argparse.Namespace) -> int:
    """Render episodes of a checkpoint (or the zero policy) to MP4, or open the interactive viewer."""
    from astrostab.eval.protocol import make_eval_env
    from astrostab.train.policy import load_policy

    checkpoint = _checkpoint(args.checkpoint)
    level = _parse_level(args.level)
    for flag in ("episodes", "width", "height"):
        _at_least(getattr(args, flag), f"--{flag}")
    if not args.viewer:
        _writable_file(args.out, "--out")
        _replacing(args.out)
    actor, cfg, payload = load_policy(checkpoint)
    reached = int(payload["env_state"]["curriculum"]["max_level_reached"])
    env = make_eval_env(cfg, args.seed, level, reached)
    policy = None if args.policy == "zero" else actor
    if args.viewer:
        from astrostab.eval.video import open_viewer

        open_viewer(env, policy)
        return 0
    from astrostab.eval.video import render_episode

    # seed=None: the fresh eval env's own episodes, so `play --seed 42` shows what `eval --seeds 42` judges
    out = render_episode(env, policy, args.out, episodes=args.episodes, seed=None, fast=not args.hq,
                         width=args.width, height=args.height, label=f"{cfg.task}, seed {args.seed}")
    print(f"wrote {out}")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    """ONNX and TorchScript of the actor (normalization included), the MJCF it was trained on and the v2 contract."""
    from astrostab.eval.export import MJCF_NAME, export_policy

    checkpoint = _checkpoint(args.checkpoint)
    out = _writable_dir(args.out or checkpoint.parent / "export", "--out")
    _replacing(*(out / name for name in ("policy.onnx", "policy.pt", MJCF_NAME, "policy_contract.json")))
    for kind, path in export_policy(checkpoint, out).items():
        print(f"wrote {kind}: {path}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    """Raw physics, env, policy, PPO update and training iteration side by side; JSON + PNG."""
    from astrostab.bench import run, run_backend

    for n in args.envs:
        _at_least(n, "--envs")
    for n in args.peer_envs if args.peer else ():
        _at_least(n, "--peer-envs")
    _at_least(args.repeats, "--repeats")
    _at_least(args.peer_workers, "--peer-workers")
    for flag in ("steps", "steps_per_env"):
        _at_least(getattr(args, flag), "--" + flag.replace("_", "-"), low=0)
    for n in args.threads:
        _at_least(n, "--threads", low=0)
    png = args.png or (str(Path(args.json).with_suffix(".png")) if args.json and args.backend is None else None)
    for flag, path in (("--json", args.json), ("--png", png)):
        if path:
            _writable_file(path, flag)
    _replacing(args.json, png)
    if args.backend is not None:  # the backend rows: physics, env and training samples/s on one device
        run_backend(args.envs, args.backend, args.device or "cpu", steps=args.steps, physics=args.physics,
                    steps_per_env=args.steps_per_env, train="train" in args.components, json_path=args.json)
        return 0

    run(
        args.envs,
        steps=args.steps,
        repeats=args.repeats,
        threads=args.threads,
        json_path=args.json,
        png_path=args.png,
        steps_per_env=args.steps_per_env,
        components=args.components,
        compile_mdp=args.compile_mdp,
        physics=args.physics,
        rss=not args.no_rss,
        peer=args.peer,
        peer_envs=args.peer_envs,
        peer_workers=args.peer_workers,
    )
    return 0


def _shown_default(action: argparse.Action) -> str:
    """A default as a user would type it: `on`/`off` for a flag, a list space-separated, `none` for an empty one."""
    value = action.default
    if action.nargs == 0:
        return "on" if value else "off"
    if isinstance(value, list | tuple):
        return " ".join(map(str, value)) or "none"
    return str(value)


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every option's default in `--help`, help text or not; an option's own "default: ..." wording wins."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text or action.default is argparse.SUPPRESS or action.required or not action.option_strings:
            return text
        return f"{text} (default: {_shown_default(action).replace('%', '%%')})".strip()

    def _format_action(self, action: argparse.Action) -> str:
        if not action.help and action.option_strings and action.default is not argparse.SUPPRESS:
            import copy

            action = copy.copy(action)  # argparse prints no help line at all for an option without help text
            action.help = self._get_help_string(action)
        return super()._format_action(action)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (the usage text is one `--help` away) and every default shown in `--help`."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _task_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--task", choices=sorted(TASKS), default=DEFAULT_TASK,
                   help="stabilize: keep the start attitude (the paper); reorient: turn upright")


def _level_arg(p: argparse.ArgumentParser, default: str, what: str = "") -> None:
    p.add_argument("--level", default=default,
                   help=f"curriculum level{what}: final (the last level, the paper's headline) | max-reached (the "
                        "highest the policy reached in training) | 1..21")


PRESETS = sorted({name for task in TASKS.values() for name in task.presets})
"""Presets any task offers (a task refuses one it lacks, by name)."""


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="astrostab", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    p = sub.add_parser("model", help="export the robot-plus-capsule MJCF")
    p.add_argument("--export", required=True, metavar="PATH", help="write one self-contained MJCF file")
    p.set_defaults(fn=_cmd_model)
    p = sub.add_parser("demo", help="evaluate the shipped policy beside the zero policy (Figure 3, MP4)")
    _task_arg(p)
    p.add_argument("--checkpoint", default=None, metavar="PATH", help="file or run directory (default: shipped)")
    p.add_argument("--episodes", type=int, default=50,
                   help="deterministic forward runs per policy (>= 1); Figure 3 and the MP4 show episode 0")
    p.add_argument("--seed", type=int, default=42, help="evaluation seed (the paper's: 42, 603, 9049)")
    _level_arg(p, "final")
    p.add_argument("--out", default="demo_out", metavar="DIR",
                   help="eval_trained.json, eval_zero.json, episodes/, figure3.png and episode.mp4 go here")
    p.add_argument("--random", action="store_true", help="random-action rollout instead (no policy needed)")
    p.add_argument("--num-envs", type=int, default=8, help="random rollout only")
    p.add_argument("--steps", type=int, default=600, help="random rollout only")
    p.add_argument("--action-std", type=float, default=0.3, help="random rollout only")
    p.set_defaults(fn=_cmd_demo)
    p = sub.add_parser("train", help="train a policy with rsl_rl PPO")
    _task_arg(p)
    p.add_argument("--preset", choices=PRESETS, default=None,
                   help="cpu: the best 2-core recipe; paper: Table 8 as written (4096 envs) (default: cpu)")
    p.add_argument("--config", metavar="JSON", default=None,
                   help="train from a saved config (a run's config.json) (default: the preset)")
    p.add_argument("--num-envs", type=int, default=None, help="override runner.num_envs (default: the preset's)")
    p.add_argument("--iterations", type=int, default=None,
                   help="total iterations of the run, runner.max_iterations (default: the preset's)")
    p.add_argument("--seed", type=int, default=None, help="override runner.seed (default: the preset's, 42)")
    _backend_args(p)
    p.add_argument("--run-dir", default=None,
                   help="where checkpoints and logs go (default: runs/<task>_<preset>_<seed>)")
    p.add_argument("--resume", metavar="DIR", default=None, help="continue the run in DIR (default: a new run)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any config field, repeatable (astrostab config lists them)")
    p.add_argument("--video-every", type=int, default=0, metavar="K",
                   help="every K iterations, an MP4 of one deterministic episode into the run dir and TensorBoard "
                        "(0: never)")
    p.add_argument("--logger", choices=["tensorboard", "wandb"], default="tensorboard",
                   help="rsl_rl's log writer (wandb needs the wandb package and WANDB_PROJECT or a login)")
    p.add_argument("--verbose", action="store_true", help="print rsl_rl's full block every iteration")
    p.add_argument("--stage", choices=["all", "ppo", "teacher"], default="all",
                   help="all: PPO, then the teacher stage where the preset has one; ppo: PPO alone; teacher: the "
                        "stage alone on the PPO checkpoint of --resume DIR")
    p.set_defaults(fn=_cmd_train)
    p = sub.add_parser("distill", help="the teacher stage alone: a tilt-table teacher distilled into a policy")
    _task_arg(p)
    p.add_argument("--checkpoint", default=None, metavar="PATH",
                   help="policy to start from, file or run directory (default: the task's shipped policy)")
    p.add_argument("--run-dir", required=True, help="where the table and model_student.pt go")
    p.add_argument("--table", default=None, metavar="NPZ",
                   help="a saved teacher_table.npz: its bins are not searched (default: search every bin, or "
                        "continue the table already in --run-dir)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override teacher.* (or any) keys, repeatable")
    p.set_defaults(fn=_cmd_distill)
    p = sub.add_parser("config", help="every config key of a task's preset: value, allowed range, meaning")
    _task_arg(p)
    p.add_argument("--preset", choices=PRESETS, default=None,
                   help="the preset to list (default: the task's cpu recipe)")
    p.set_defaults(fn=_cmd_config)
    p = sub.add_parser("eval", help="the paper's evaluation protocol on a checkpoint")
    p.add_argument("--checkpoint", required=True, metavar="PATH", help="checkpoint file or run directory")
    p.add_argument("--seeds", type=int, nargs="+", default=[42, 603, 9049], help="one env per seed (Table 3's seeds)")
    p.add_argument("--episodes", type=int, default=50, help="deterministic forward runs per seed")
    _level_arg(p, "final")
    p.add_argument("--policy", choices=["trained", "zero"], default="trained",
                   help="trained: the checkpoint's actor; zero: the do-nothing policy on the same starts")
    p.add_argument("--json", metavar="OUT", default=None, help="write the results as JSON (default: printed only)")
    p.add_argument("--record", metavar="DIR", default=None,
                   help="write one .npz per episode (default: nothing recorded)")
    p.set_defaults(fn=_cmd_eval)
    p = sub.add_parser("robustness", help="the perturbation suite: model errors, the policy beside do-nothing")
    p.add_argument("--checkpoint", required=True, metavar="PATH", help="checkpoint file or run directory")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2], help="one batched env per seed and condition")
    p.add_argument("--episodes", type=int, default=200,
                   help="episodes (worlds) per seed and condition; 400 per condition over seeds 1 and 2 give "
                        "intervals of +-4 points, narrow enough to judge a 75 or 85 %% target")
    p.add_argument("--conditions", nargs="+", default=None, metavar="NAME",
                   help="conditions to run, by name (default: the whole suite; see docs/robustness.md)")
    p.add_argument("--sweep", metavar="PNG", default=None,
                   help="also run the friction and push sweeps and draw success against them (default: no sweep)")
    p.add_argument("--json", metavar="OUT", default=None, help="write the results as JSON (default: printed only)")
    p.add_argument("--record", metavar="DIR", default=None,
                   help="write one .npz per episode, as eval --record (default: nothing recorded)")
    p.set_defaults(fn=_cmd_robustness)
    p = sub.add_parser("plot", help="Figure 2, Figure 3 and the robustness map")
    p.add_argument("--run", metavar="DIR", default=None,
                   help="training run directory (Figure 2) (default: no Figure 2)")
    p.add_argument("--episode", metavar="NPZ", default=None,
                   help="recorded forward run, from eval --record (Figure 3) (default: none)")
    p.add_argument("--checkpoint", metavar="PATH", default=None,
                   help="run seed 42 once for Figure 3 (and --robustness) (default: none)")
    _level_arg(p, "final", " of --checkpoint's Figure 3 (the robustness map is always at the final level)")
    p.add_argument("--robustness", action="store_true", help="success over initial speed x tilt (needs --checkpoint)")
    p.add_argument("--speeds", type=float, nargs="+", default=[0.05, 0.1, 0.15, 0.2, 0.3],
                   help="initial linear speeds of the map, m/s")
    p.add_argument("--tilts", type=float, nargs="+", default=[5.0, 10.0, 15.0, 20.0, 25.0, 30.0],
                   help="initial tilts of the map, degrees")
    p.add_argument("--cell-episodes", type=int, default=16, help="episodes per map cell (speeds x tilts cells)")
    p.add_argument("--out", default="figures", metavar="DIR", help="directory of the PNGs")
    p.set_defaults(fn=_cmd_plot)
    p = sub.add_parser("play", help="render episodes to MP4 or open the viewer")
    p.add_argument("--checkpoint", required=True, metavar="PATH", help="checkpoint file or run directory")
    p.add_argument("--out", default="episode.mp4", metavar="MP4", help="the video file")
    p.add_argument("--episodes", type=int, default=1, help="episodes in the video, one after the other")
    p.add_argument("--seed", type=int, default=42, help="seed of the episodes' starts")
    _level_arg(p, "final")
    p.add_argument("--policy", choices=["trained", "zero"], default="trained",
                   help="trained: the checkpoint's actor; zero: the do-nothing policy")
    p.add_argument("--width", type=int, default=640, help="video width, pixels")
    p.add_argument("--height", type=int, default=480, help="video height, pixels")
    p.add_argument("--hq", action="store_true", help="shadows and reflections (slow on software OpenGL)")
    p.add_argument("--viewer", action="store_true", help="interactive MuJoCo viewer (desktop) instead of --out")
    p.set_defaults(fn=_cmd_play)
    p = sub.add_parser("export", help="ONNX + TorchScript actor (normalization included), its MJCF and contract")
    p.add_argument("--checkpoint", required=True, metavar="PATH", help="checkpoint file or run directory")
    p.add_argument("--out", default=None, metavar="DIR", help="directory of the four files (default: export/ beside "
                                                               "the checkpoint)")
    p.set_defaults(fn=_cmd_export)
    p = sub.add_parser("bench", help="throughput of physics, env, policy, PPO and training, side by side")
    p.add_argument("--envs", type=int, nargs="+", default=[64, 256, 1024, 2048], help="numbers of envs to measure")
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="thread counts (0: one per core)")
    p.add_argument("--steps", type=int, default=0, help="policy steps per measurement (0: about 20k samples)")
    p.add_argument("--repeats", type=int, default=3, help="best of this many alternating rounds")
    p.add_argument("--steps-per-env", type=int, default=0, help="PPO rollout length (0: the cpu recipe's)")
    p.add_argument("--components", nargs="+", default=["raw", "env", "env_compiled", "policy", "ppo", "train"],
                   choices=["raw", "env", "env_compiled", "policy", "ppo", "train"],
                   help="raw physics is always measured; env_compiled: the env with env.compile_mdp=true")
    p.add_argument("--no-rss", action="store_true", help="skip the peak-RSS subprocesses")
    p.add_argument("--peer", action="store_true", help="add gymnasium Sync/AsyncVectorEnv peer rows")
    p.add_argument("--peer-envs", type=int, nargs="+", default=[256], help="numbers of envs of the --peer rows")
    p.add_argument("--peer-workers", type=int, default=2, help="AsyncVectorEnv subprocesses")
    p.add_argument("--physics", choices=["paper", "cpu"], default="paper",
                   help="paper: 1 ms x 10 substeps, as the targets are set; cpu: the cpu recipe's 2 ms x 5")
    p.add_argument("--compile-mdp", action="store_true",
                   help="the ppo and train rows step the env with env.compile_mdp=true (the env row stays eager)")
    p.add_argument("--backend", choices=["rollout", "warp"], default=None,
                   help="instead of the full table: physics, env and training samples/s of this backend on --device "
                        "(default: the full table)")
    p.add_argument("--device", default=None, help="with --backend: cpu, cuda or cuda:N (default: cpu)")
    p.add_argument("--json", metavar="OUT", default=None,
                   help="write the results, updated after every configuration (default: printed only)")
    p.add_argument("--png", metavar="OUT", default=None,
                   help="scaling plot (default: next to --json, or none without it)")
    p.set_defaults(fn=_cmd_bench)
    return parser


def _stdout_closed() -> bool:
    """Whether stdout's reader went away (`astrostab config | head`), not some other pipe of the command."""
    import select

    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
    except (AttributeError, OSError, ValueError):  # no poll (Windows) or no real file (captured): trust the error
        return not hasattr(select, "poll")
    return any(events & (select.POLLERR | select.POLLHUP) for _, events in poller.poll(0))


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so the interpreter's own flush at exit does not fail again (Python's docs' recipe)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def main(argv: list[str] | None = None) -> int:
    """`astrostab`: errors are one line on stderr and exit 2; a reader that leaves early (`| head`) ends it quietly."""
    command = "?"
    try:
        try:
            args = build_parser().parse_args(argv)
        finally:
            sys.stdout.flush()  # --help's text: a closed stdout shows here, not in the interpreter's exit
        command = args.command
        code = args.fn(args)
        sys.stdout.flush()
        return code
    except BrokenPipeError as e:
        if _stdout_closed():
            _silence_stdout()
            return 0
        print(f"astrostab {command}: error: {e}", file=sys.stderr)
        return 2
    except (ConfigError, CheckpointError, FileNotFoundError, ValueError, OSError) as e:
        print(f"astrostab {command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        hint = " (checkpoints are written atomically: `astrostab train --resume RUN_DIR` continues)"
        print(f"astrostab {command}: interrupted" + (hint if command == "train" else ""), file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
