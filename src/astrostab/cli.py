"""astrostab: train, evaluate, play, export and benchmark attitude-stabilization policies of a robot astronaut."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from astrostab.config import ConfigError
from astrostab.tasks import DEFAULT_TASK, TASKS, get_task
from astrostab.train.checkpoint import CheckpointError
from astrostab.train.config import RECIPES


def _checkpoint(path: str) -> Path:
    """A checkpoint file, or a run directory's newest valid checkpoint."""
    p = Path(path)
    if p.is_dir():
        from astrostab.train.checkpoint import checkpoints_in, latest_checkpoint
        from astrostab.train.teacher import STUDENT_FILE, current_student

        if not (p / "model_latest.pt").is_file() and not checkpoints_in(p):
            if (p / STUDENT_FILE).is_file():  # `astrostab distill`'s directory: the student alone
                return p / STUDENT_FILE
            raise FileNotFoundError(f"--checkpoint {p}: a directory without checkpoints (model_*.pt)")
        found, payload = latest_checkpoint(p)
        return current_student(p, payload["iter"]) or found  # a student of the last PPO iteration is the policy
    if not p.is_file():
        raise FileNotFoundError(f"--checkpoint {p} does not exist (neither a checkpoint file nor a run directory)")
    return p


def _writable_file(path: str, flag: str) -> Path:
    """`path` if a file can be written there; an OSError naming the flag otherwise (before any work is done)."""
    import os

    out = Path(path)
    parent = out.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OSError(f"{flag} {out}: cannot create directory {parent} ({e.strerror or e})") from None
    if not os.access(parent, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise OSError(f"{flag} {out}: not writable")
    return out


def _shipped(task: str) -> Path:
    from astrostab.robot import ASSETS

    rel = get_task(task).shipped_policy
    return ASSETS / rel if rel else ASSETS / "policies" / f"{task}.pt"


def _cmd_model(args: argparse.Namespace) -> int:
    from astrostab.robot import export_xml

    path = export_xml(args.export)
    print(f"wrote {path}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    """Evaluate the shipped policy with the paper's protocol beside the zero policy; write Figure 3 and an MP4."""
    checkpoint = _checkpoint(args.checkpoint) if args.checkpoint else _shipped(args.task)
    if args.random or not checkpoint.is_file():
        if not args.random:
            print(f"no shipped policy at {checkpoint}: running the random-action rollout instead")
        return _random_rollout(args)
    from astrostab.eval import figures
    from astrostab.eval.policy import load_policy
    from astrostab.eval.protocol import evaluate, make_eval_env, table3, write_json
    from astrostab.eval.video import render_episode

    out = Path(args.out)
    actor, cfg, payload = load_policy(checkpoint)
    reached = int(payload["env_state"]["curriculum"]["max_level_reached"])
    level = _parse_level(args.level)
    print(f"policy {checkpoint} (curriculum level reached in training: {reached})")
    common = {"seeds": (args.seed,), "episodes": args.episodes, "level": level, "max_level_reached": reached}
    trained = evaluate(cfg, actor, record_dir=out / "episodes", **common)
    zero = evaluate(cfg, None, **common)
    write_json(trained, out / "eval_trained.json")
    write_json(zero, out / "eval_zero.json")
    final = " (final level)" if trained["final_level"] else ""
    print(f"level {trained['level']}{final}, {args.episodes} deterministic forward runs, seed {args.seed}:")
    print(table3([trained, zero], paper=True))
    print("(zero: the do-nothing policy, action 0 = the open-loop brace; paper: Table 3, at its highest level)")
    episodes = sorted((out / "episodes" / f"seed_{args.seed}").glob("episode_*.npz"))
    print(f"wrote {figures.figure3(episodes[0], out / 'figure3.png', trained['thresholds'])}")
    env = make_eval_env(cfg, args.seed, level, reached)
    print(f"wrote {render_episode(env, actor, out / 'episode.mp4', seed=args.seed, fast=True)}")
    env.close()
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
    cfg = apply_overrides(cfg, overrides)
    if not args.resume:
        preset = args.preset or ("config" if args.config else get_task(cfg.task).default_preset)
        run_dir = Path(args.run_dir or f"runs/{cfg.task}_{preset}_{cfg.runner.seed}")
    if args.video_every < 0:
        raise ValueError(f"--video-every must be >= 0, got {args.video_every}")
    train(cfg, run_dir, resume=bool(args.resume), verbose=args.verbose, video_every=args.video_every,
          logger=args.logger)
    return 0


def _cmd_distill(args: argparse.Namespace) -> int:
    """The teacher stage alone, from a trained policy: tilt-table search (or a saved table), DAgger, a student."""
    import shutil

    from astrostab.config import apply_overrides
    from astrostab.eval.policy import load_policy
    from astrostab.train.teacher import TABLE_FILE, run_stage

    if args.checkpoint and Path(args.checkpoint).is_dir():  # a run: start from its PPO actor, not its student
        from astrostab.train.checkpoint import latest_checkpoint

        checkpoint, _ = latest_checkpoint(args.checkpoint)
    else:
        checkpoint = _checkpoint(args.checkpoint) if args.checkpoint else _shipped(args.task)
    _, cfg, payload = load_policy(checkpoint)
    cfg = apply_overrides(cfg, ["teacher.enabled=true", *args.set])  # the config check refuses a fixed target
    run_dir = Path(args.run_dir)
    table = Path(args.table) if args.table else None
    if table is not None and not table.is_file():
        raise FileNotFoundError(f"--table {table}: no such file")
    run_dir.mkdir(parents=True, exist_ok=True)
    if table is not None and table.resolve() != (run_dir / TABLE_FILE).resolve():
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
                   help="override env.sim.backend: rollout (native MuJoCo, CPU threads) or warp (MuJoCo Warp)")
    p.add_argument("--device", default=None, help="override runner.device: cpu, cuda or cuda:N (cuda needs warp)")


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
    from astrostab.eval.policy import load_policy
    from astrostab.eval.protocol import evaluate, table3, write_json

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    level = _parse_level(args.level)
    actor, cfg, payload = load_policy(_checkpoint(args.checkpoint))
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


def _cmd_plot(args: argparse.Namespace) -> int:
    """Figure 2 from a run's metrics, Figure 3 from one recorded forward run, and a robustness map."""
    from astrostab.eval import figures

    out = Path(args.out)
    if args.run:
        metrics = Path(args.run) / "metrics.jsonl"
        if not metrics.is_file():
            raise FileNotFoundError(f"--run {args.run}: no metrics.jsonl in that run directory")
        print(f"wrote {figures.figure2(metrics, out / 'figure2.png')}")
    if args.episode:
        print(f"wrote {figures.figure3(Path(args.episode), out / 'figure3.png')}")
    if args.checkpoint:
        import tempfile

        from astrostab.eval.policy import load_policy
        from astrostab.eval.protocol import evaluate

        actor, cfg, payload = load_policy(_checkpoint(args.checkpoint))
        reached = int(payload["env_state"]["curriculum"]["max_level_reached"])
        level = _parse_level(args.level)
        with tempfile.TemporaryDirectory() as tmp:
            res = evaluate(cfg, actor, seeds=(42,), episodes=1, level=level, max_level_reached=reached, record_dir=tmp)
            npz = Path(tmp) / "seed_42" / "episode_000.npz"
            print(f"wrote {figures.figure3(npz, out / 'figure3.png', res['thresholds'])}")
        if args.robustness:
            grid = figures.robustness_grid(
                cfg, actor, args.speeds, args.tilts, episodes_per_cell=args.cell_episodes, seed=42
            )
            print(f"wrote {figures.robustness_map(grid, out / 'robustness_map.png')}")
    if not (args.run or args.episode or args.checkpoint):
        raise ValueError("plot needs --run DIR, --episode NPZ or --checkpoint PATH")
    return 0


def _cmd_play(args: argparse.Namespace) -> int:
    """Render episodes of a checkpoint (or the zero policy) to MP4, or open the interactive viewer."""
    from astrostab.eval.policy import load_policy
    from astrostab.eval.protocol import make_eval_env

    if not args.viewer:
        _writable_file(args.out, "--out")
    actor, cfg, payload = load_policy(_checkpoint(args.checkpoint))
    reached = int(payload["env_state"]["curriculum"]["max_level_reached"])
    env = make_eval_env(cfg, args.seed, _parse_level(args.level), reached)
    policy = None if args.policy == "zero" else actor
    if args.viewer:
        from astrostab.eval.video import open_viewer

        open_viewer(env, policy)
        return 0
    from astrostab.eval.video import render_episode

    out = render_episode(env, policy, args.out, episodes=args.episodes, seed=args.seed, fast=not args.hq,
                         width=args.width, height=args.height)
    print(f"wrote {out}")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    """ONNX and TorchScript of the actor (normalization included), the MJCF it was trained on and the v2 contract."""
    from astrostab.eval.export import export_policy

    checkpoint = _checkpoint(args.checkpoint)
    out = Path(args.out) if args.out else checkpoint.parent / "export"
    for kind, path in export_policy(checkpoint, out).items():
        print(f"wrote {kind}: {path}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    """Raw physics, env, policy, PPO update and training iteration side by side; JSON + PNG."""
    from astrostab.bench import run, run_backend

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


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (the usage text is one `--help` away) and defaults shown in `--help`."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", argparse.ArgumentDefaultsHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _task_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--task", choices=sorted(TASKS), default=DEFAULT_TASK,
                   help="stabilize: keep the start attitude (the paper); reorient: turn upright")


def _level_arg(p: argparse.ArgumentParser, default: str) -> None:
    p.add_argument("--level", default=default, help="curriculum level: final | max-reached | 1..21")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="astrostab", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    p = sub.add_parser("model", help="export the robot-plus-capsule MJCF")
    p.add_argument("--export", required=True, metavar="PATH", help="write one self-contained MJCF file")
    p.set_defaults(fn=_cmd_model)
    p = sub.add_parser("demo", help="evaluate the shipped policy beside the zero policy (Figure 3, MP4)")
    _task_arg(p)
    p.add_argument("--checkpoint", default=None, metavar="PATH", help="file or run directory (default: shipped)")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=42)
    _level_arg(p, "final")
    p.add_argument("--out", default="demo_out", metavar="DIR")
    p.add_argument("--random", action="store_true", help="random-action rollout instead (no policy needed)")
    p.add_argument("--num-envs", type=int, default=8, help="random rollout only")
    p.add_argument("--steps", type=int, default=600, help="random rollout only")
    p.add_argument("--action-std", type=float, default=0.3, help="random rollout only")
    p.set_defaults(fn=_cmd_demo)
    p = sub.add_parser("train", help="train a policy with rsl_rl PPO")
    _task_arg(p)
    p.add_argument("--preset", choices=list(RECIPES), default=None,
                   help="cpu: the best 2-core recipe (the default); paper: Table 8 as written (4096 envs)")
    p.add_argument("--config", metavar="JSON", default=None, help="train from a saved config (a run's config.json)")
    p.add_argument("--num-envs", type=int, default=None, help="override runner.num_envs")
    p.add_argument("--iterations", type=int, default=None, help="total iterations of the run (runner.max_iterations)")
    p.add_argument("--seed", type=int, default=None, help="override runner.seed")
    _backend_args(p)
    p.add_argument("--run-dir", default=None, help="default: runs/<task>_<preset>_<seed>")
    p.add_argument("--resume", metavar="DIR", default=None, help="continue the run in DIR")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any config field (astrostab config lists them)")
    p.add_argument("--video-every", type=int, default=0, metavar="K",
                   help="every K iterations, an MP4 of one deterministic episode into the run dir and TensorBoard")
    p.add_argument("--logger", choices=["tensorboard", "wandb"], default="tensorboard",
                   help="rsl_rl's log writer (wandb needs the wandb package and WANDB_PROJECT or a login)")
    p.add_argument("--verbose", action="store_true", help="print rsl_rl's full block every iteration")
    p.set_defaults(fn=_cmd_train)
    p = sub.add_parser("distill", help="the teacher stage alone: a tilt-table teacher distilled into a policy")
    _task_arg(p)
    p.add_argument("--checkpoint", default=None, metavar="PATH", help="policy to start from (default: shipped)")
    p.add_argument("--run-dir", required=True, help="where the table and model_student.pt go")
    p.add_argument("--table", default=None, metavar="NPZ", help="a saved teacher_table.npz: its bins are not searched")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override teacher.* (or any) keys")
    p.set_defaults(fn=_cmd_distill)
    p = sub.add_parser("config", help="every config key of a task's preset: value, allowed range, meaning")
    _task_arg(p)
    p.add_argument("--preset", choices=list(RECIPES), default=None, help="default: the task's cpu recipe")
    p.set_defaults(fn=_cmd_config)
    p = sub.add_parser("eval", help="the paper's evaluation protocol on a checkpoint")
    p.add_argument("--checkpoint", required=True, metavar="PATH", help="checkpoint file or run directory")
    p.add_argument("--seeds", type=int, nargs="+", default=[42, 603, 9049])
    p.add_argument("--episodes", type=int, default=50)
    _level_arg(p, "max-reached")
    p.add_argument("--policy", choices=["trained", "zero"], default="trained")
    p.add_argument("--json", metavar="OUT", default=None)
    p.add_argument("--record", metavar="DIR", default=None, help="write one .npz per episode")
    p.set_defaults(fn=_cmd_eval)
    p = sub.add_parser("plot", help="Figure 2, Figure 3 and the robustness map")
    p.add_argument("--run", metavar="DIR", help="training run directory (Figure 2)")
    p.add_argument("--episode", metavar="NPZ", help="recorded forward run (Figure 3)")
    p.add_argument("--checkpoint", metavar="PATH", help="run seed 42 once for Figure 3 (and --robustness)")
    _level_arg(p, "max-reached")
    p.add_argument("--robustness", action="store_true", help="success over initial speed x tilt (needs --checkpoint)")
    p.add_argument("--speeds", type=float, nargs="+", default=[0.05, 0.1, 0.15, 0.2, 0.3])
    p.add_argument("--tilts", type=float, nargs="+", default=[5.0, 10.0, 15.0, 20.0, 25.0, 30.0])
    p.add_argument("--cell-episodes", type=int, default=16)
    p.add_argument("--out", default="figures", metavar="DIR")
    p.set_defaults(fn=_cmd_plot)
    p = sub.add_parser("play", help="render episodes to MP4 or open the viewer")
    p.add_argument("--checkpoint", required=True, metavar="PATH", help="checkpoint file or run directory")
    p.add_argument("--out", default="episode.mp4")
    p.add_argument("--episodes", type=int, default=1)
    p.add_argument("--seed", type=int, default=42)
    _level_arg(p, "max-reached")
    p.add_argument("--policy", choices=["trained", "zero"], default="trained")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--hq", action="store_true", help="shadows and reflections (slow on software OpenGL)")
    p.add_argument("--viewer", action="store_true", help="interactive MuJoCo viewer (desktop)")
    p.set_defaults(fn=_cmd_play)
    p = sub.add_parser("export", help="ONNX + TorchScript actor (normalization included), its MJCF and contract")
    p.add_argument("--checkpoint", required=True, metavar="PATH", help="checkpoint file or run directory")
    p.add_argument("--out", default=None, metavar="DIR", help="default: export/ beside the checkpoint")
    p.set_defaults(fn=_cmd_export)
    p = sub.add_parser("bench", help="throughput of physics, env, policy, PPO and training, side by side")
    p.add_argument("--envs", type=int, nargs="+", default=[64, 256, 1024, 2048])
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="thread counts (0: one per core)")
    p.add_argument("--steps", type=int, default=0, help="policy steps per measurement (0: auto)")
    p.add_argument("--repeats", type=int, default=3, help="best of this many alternating rounds")
    p.add_argument("--steps-per-env", type=int, default=0, help="PPO rollout length (0: the cpu recipe's)")
    p.add_argument("--components", nargs="+", default=["raw", "env", "env_compiled", "policy", "ppo", "train"],
                   choices=["raw", "env", "env_compiled", "policy", "ppo", "train"],
                   help="raw physics is always measured; env_compiled: the env with env.compile_mdp=true")
    p.add_argument("--no-rss", action="store_true", help="skip the peak-RSS subprocesses")
    p.add_argument("--peer", action="store_true", help="add gymnasium Sync/AsyncVectorEnv peer rows")
    p.add_argument("--peer-envs", type=int, nargs="+", default=[256])
    p.add_argument("--peer-workers", type=int, default=2, help="AsyncVectorEnv subprocesses")
    p.add_argument("--physics", choices=["paper", "cpu"], default="paper",
                   help="paper: 1 ms x 10 substeps, as the targets are set; cpu: the cpu recipe's 2 ms x 5")
    p.add_argument("--compile-mdp", action="store_true",
                   help="the ppo and train rows step the env with env.compile_mdp=true (the env row stays eager)")
    p.add_argument("--backend", choices=["rollout", "warp"], default=None,
                   help="instead of the full table: physics, env and training samples/s of this backend on --device")
    p.add_argument("--device", default=None, help="with --backend: cpu, cuda or cuda:N (default cpu)")
    p.add_argument("--json", metavar="OUT", default=None)
    p.add_argument("--png", metavar="OUT", default=None, help="scaling plot (default: next to --json)")
    p.set_defaults(fn=_cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering unless the user chose a backend
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except (ConfigError, CheckpointError, FileNotFoundError, ValueError, OSError) as e:
        print(f"astrostab {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
