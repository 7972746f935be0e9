"""Ship a trained policy: a slim copy of a checkpoint plus a card with its measured figures."""

from __future__ import annotations

import json
from pathlib import Path

from astrostab.train.checkpoint import POLICY_KEYS, load_checkpoint, slim_policy


def _metrics(run_dir: Path) -> list[dict]:
    rows = []
    path = run_dir / "metrics.jsonl"
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                continue  # a line cut by a crash
    return rows


def ship(
    checkpoint: str | Path, dest: str | Path, eval_json: str | Path | None = None, zero_json: str | Path | None = None
) -> tuple[Path, Path]:
    """Write `dest` (.pt, policy only) and `dest` with .md (the card) for a checkpoint of a run directory."""
    checkpoint, dest = Path(checkpoint), Path(dest)
    payload = load_checkpoint(checkpoint)
    run_dir = checkpoint.parent
    rows = [r for r in _metrics(run_dir) if r["iteration"] < payload["iter"]]
    curriculum = payload["env_state"]["curriculum"]
    commits = (run_dir / "git_commit.txt").read_text().split("\n") if (run_dir / "git_commit.txt").is_file() else []
    commit = "`, `".join(c.strip() for c in commits if c.strip()) or "?"  # one line per (resumed) process
    policy = slim_policy(checkpoint, dest)
    cfg = load_checkpoint(policy, POLICY_KEYS)["config"]
    first_at = {}
    for r in rows:
        first_at.setdefault(r["level"], r)
    lines = [
        f"# Policy card: {dest.name}",
        "",
        f"- source: `{run_dir.name}/{checkpoint.name}` (iteration {payload['iter'] - 1}), commit `{commit}`",
        f"- preset/config: `{dest.with_suffix('.json').name}` (the resolved training config)",
        f"- seed {cfg['runner']['seed']}, {cfg['runner']['num_envs']} envs"
        f" x {cfg['runner']['num_steps_per_env']} steps per iteration",
        f"- curriculum level at save: {curriculum['level']}, highest reached: {curriculum['max_level_reached']}",
    ]
    if rows:
        last = rows[-1]
        lines += [
            f"- env steps: {last['env_steps']:,}; wall time: {last['wall_s'] / 3600:.2f} h on the training machine",
            f"- training success rate (last 50 episodes, stochastic policy): {last['success_rate_50']}",
            "",
            "| level | first reached at iteration | env steps | wall time |",
            "|---|---|---|---|",
            *[
                f"| {lv} | {r['iteration']} | {r['env_steps']:,} | {r['wall_s'] / 60:.1f} min |"
                for lv, r in first_at.items()
            ],
        ]
    if eval_json is not None:
        ev = json.loads(Path(eval_json).read_text())
        zero = json.loads(Path(zero_json).read_text()) if zero_json is not None else None
        episodes = sorted({v["episodes"] for v in ev["seeds"].values()})
        runs = "/".join(str(e) for e in episodes)
        lines += ["", f"Evaluation (`astrostab eval`, level {ev['level']}, {runs} deterministic runs per seed):", ""]
        lines += ["| seed | trained | zero policy |", "|---|---|---|"]
        for seed, v in ev["seeds"].items():
            z = f"{100 * zero['seeds'][seed]['success_rate']:.0f}%" if zero else "-"
            lines.append(f"| {seed} | {100 * v['success_rate']:.0f}% ({v['successes']}/{v['episodes']}) | {z} |")
    card = dest.with_suffix(".md")
    card.write_text("\n".join(lines) + "\n")
    dest.with_suffix(".json").write_text(json.dumps(cfg, indent=2) + "\n")
    return policy, card
