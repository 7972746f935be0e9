"""Does a brace that presses harder hold on a less grippy capsule? Constant actions that straighten the knees and
elbows by `press` (0 = the brace, 1 = straight), first episodes of 128 worlds at the final level, `stabilize`.

    PYTHONPATH=src python research/friction/press_probe.py [FRICTIONS [PRESSES [OVERRIDE ...]]]
"""

from __future__ import annotations

import torch

import astrostab
from astrostab.envs.terminations import REASONS
from astrostab.robot import JOINT_NAMES, POSTURES

N = 128
FRICTIONS = (0.5, 1.0, 1.5)
PRESSES = (-2.0, -1.5, -1.0, -0.5, 0.0, 0.5, 1.0)
J = {n: i for i, n in enumerate(JOINT_NAMES)}


def main() -> None:
    import sys

    frictions = tuple(float(x) for x in sys.argv[1].split(",")) if len(sys.argv) > 1 else FRICTIONS
    presses = tuple(float(x) for x in sys.argv[2].split(",")) if len(sys.argv) > 2 else PRESSES
    extra = sys.argv[3:]  # more env overrides, e.g. randomization.tilt_axis=random
    torch.set_num_threads(1)
    brace = POSTURES["brace"]
    for friction in frictions:
        for press in presses:
            env = astrostab.make_env("stabilize", num_envs=N, seed=11, overrides=[
                "curriculum.start_level=21", "curriculum.enabled=false",
                f"domain.friction_scale={friction},{friction}", *extra])
            a = torch.zeros(N, 26)
            scale = env.cfg.actions.residual_scale_rad
            for s in ("left", "right"):  # toward 0 rad (straight) by `press` of the brace's bend
                a[:, J[f"{s}_leg_knee"]] = -press * brace[f"{s}_leg_knee"] / scale
                a[:, J[f"{s}_arm_elbow_pitch"]] = -press * brace[f"{s}_arm_elbow_pitch"] / scale
            ended = torch.zeros(N, dtype=torch.bool)
            reason = torch.full((N,), -1)
            for _ in range(env.max_episode_length):
                _, _, dones, _ = env.step(a)
                first = dones & ~ended
                reason[first] = env.reason[first]
                ended |= dones
            wins = int((reason == REASONS.index("success")).sum())
            counts = {r: int((reason == i).sum()) for i, r in enumerate(REASONS) if int((reason == i).sum())}
            tag = " ".join(extra)
            print(f"friction x{friction} press {press:+.1f} {tag}: success {wins}/{N} | {counts}", flush=True)
            env.close()


if __name__ == "__main__":
    main()
