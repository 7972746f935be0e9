"""Why episodes time out under a friction scale: the success criteria's margins in the last second, and whether
the base's speed there is a steady creep or a sway (research).

    PYTHONPATH=src python research/friction/timeout_probe.py 1.5 [0.5 1.0] [--kd 2.0] [--teacher | --zero]
        [--fb-scale X] [--no-table] [--cone elliptic] [--impratio R] [--policy PATH]

--teacher runs the policy file's teacher (its table by start attitude plus its feedback) instead of the student;
--zero the brace (action 0); --fb-scale scales the teacher's feedback, --no-table zeroes its table; --cone sets
env.sim.cone (the policy file trained on `pyramidal`), --impratio MuJoCo's ratio of frictional
to normal constraint impedance (elliptic cones only);
--policy the policy file (default: the shipped `stabilize.pt`).
"""

from __future__ import annotations

import sys

import torch

from astrostab.envs.terminations import REASONS
from astrostab.eval.protocol import eval_env_cfg
from astrostab.tasks import make_env
from astrostab.teacher.table import TiltTable
from astrostab.train.policy import deterministic_actions, load_policy


@torch.no_grad()
def main() -> None:
    torch.set_num_threads(1)
    argv = sys.argv[1:]
    path = "src/astrostab/assets/policies/stabilize.pt"
    if "--policy" in argv:
        path = argv.pop(argv.index("--policy") + 1)
        argv.remove("--policy")
    actor, cfg, _ = load_policy(path)
    fb_scale = float(argv.pop(argv.index("--fb-scale") + 1)) if "--fb-scale" in argv else 1.0
    impratio = float(argv.pop(argv.index("--impratio") + 1)) if "--impratio" in argv else None
    cone = argv.pop(argv.index("--cone") + 1) if "--cone" in argv else cfg.env.sim.cone
    args = [a for a in argv if a not in ("--teacher", "--zero", "--fb-scale", "--no-table", "--impratio", "--cone")]
    mode = "teacher" if "--teacher" in sys.argv else "zero" if "--zero" in sys.argv else "student"
    payload = torch.load(path, weights_only=True)
    tc = cfg.teacher
    max_deg = float(max(cfg.env.curriculum.euler_range_max_deg))
    table = payload["teacher_table"] * (0.0 if "--no-table" in argv else 1.0)
    teacher = TiltTable(table, tc.bin_deg, max_deg, fb_scale * payload["teacher_feedback"],
                        tc.feedback_damping_s, by_start=True)
    kd = float(args[args.index("--kd") + 1]) if "--kd" in args else 1.0
    scales = [float(x) for x in (args[: args.index("--kd")] if "--kd" in args else args)]
    for scale in scales:
        env_cfg = eval_env_cfg(cfg.env)
        env_cfg.domain.friction_scale, env_cfg.domain.kd_scale = (scale, scale), (kd, kd)
        env_cfg.sim.cone = cone
        env = make_env(cfg.task, cfg=env_cfg, num_envs=100, seed=1)
        env.curriculum.pin("final")
        if impratio is not None:
            for m in [env.sim.model, *(getattr(env.sim, "_models", None) or [])]:  # per-world copies too
                m.opt.impratio = impratio
        obs, _ = env.reset()
        p, n = env.curriculum.params, env.num_envs
        ended = torch.zeros(n, dtype=torch.bool)
        reason = torch.full((n,), -1)
        last = {k: torch.zeros(n, 100) for k in ("v", "att", "w")}  # each episode's last second
        vel, pos = torch.zeros(n, 100, 3), torch.zeros(n, 100, 3)
        for t in range(env.max_episode_length):
            s = env.state
            for k, x in (("v", s.lin_speed), ("att", s.attitude_error), ("w", s.ang_speed)):
                last[k][:, t % 100] = torch.where(ended, last[k][:, t % 100], x)
            for buf, x in ((vel, s.base_lin_vel), (pos, s.base_pos)):
                buf[:, t % 100] = torch.where(ended[:, None], buf[:, t % 100], x)
            if mode == "student":
                act = deterministic_actions(actor, obs)
            elif mode == "teacher":
                act = teacher.act(env.state, env.start_quat)
            else:
                act = torch.zeros(n, env.num_actions)
            obs, _, dones, _ = env.step(act)
            first = dones & ~ended
            reason[first] = env.reason[first]
            ended |= dones
            if bool(ended.all()):
                break
        out = reason == REASONS.index("time_out")
        ends = {REASONS[i]: int((reason == i).sum()) for i in range(len(REASONS)) if int((reason == i).sum())}
        setting = (f"{mode} (fb x{fb_scale}{', no table' if '--no-table' in argv else ''}), friction x{scale}, "
                   f"kd x{kd}, {cone} cone{'' if impratio is None else f', impratio {impratio}'}")
        print(f"{setting}: {int((reason == REASONS.index('success')).sum())}/{n} success, "
              f"{int(out.sum())} time-outs; thresholds v {p.lin_vel_min_mps} m/s, att {p.attitude_min_deg} deg, "
              f"w {p.ang_vel_min_radps} rad/s; ends {ends}", flush=True)
        if bool(out.any()):
            v, att, w = (last[k][out].mean(dim=1) for k in ("v", "att", "w"))
            print(f"  time-outs, last second's mean: v {v.median():.4f} m/s "
                  f"(over: {int((v > p.lin_vel_min_mps).sum())}),"
                  f" att {torch.rad2deg(att).median():.2f} deg (over: {int((att > p.attitude_min_rad).sum())}),"
                  f" w {w.median():.4f} rad/s (over: {int((w > p.ang_vel_min_radps).sum())})", flush=True)
            v_out = vel[out]
            travel = (pos[out].max(1).values - pos[out].min(1).values).norm(dim=-1)
            print(f"  creep or sway: |mean v| {v_out.mean(1).norm(dim=-1).median():.4f} m/s against mean |v| "
                  f"{v_out.norm(dim=-1).mean(1).median():.4f} m/s, travel {travel.median():.4f} m; mean |v| per base "
                  f"axis {[round(x, 4) for x in v_out.abs().mean((0, 1)).tolist()]}", flush=True)
        env.close()


if __name__ == "__main__":
    main()
