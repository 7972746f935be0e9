"""Frame-stack push: the sliding window against the whole-history shift it replaced (prints figures; not a test)

    python benchmarks/frame_stack.py --envs 256 --rounds 7

The shift is the pre-b9b76cd `FrameStack.push` (two buffers, `dst[:, :-d] = src[:, d:]`, ~1.3 MB per
push for the actor at 256 envs), kept here as the baseline. Both are pushed alternately in one process, one
torch thread as inside `env.step`, actor (15 x 88) and critic (3 x 99) per step; the median round is printed
with the ratio. Both must hold the same frames: that is checked first.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from astrostab.env.observations import ACTOR_FRAME_DIM, CRITIC_FRAME_DIM, FrameStack


class ShiftStack:
    """The replaced design: the newest frame appended by shifting the whole flattened history by one frame."""

    def __init__(self, num_envs: int, frames: int, dim: int):
        self.dim = dim
        self._bufs = [torch.zeros(num_envs, frames * dim) for _ in range(2)]
        self._cur = 0

    @property
    def current(self) -> torch.Tensor:
        return self._bufs[self._cur]

    def push(self, frame: torch.Tensor) -> torch.Tensor:
        src, dst = self._bufs[self._cur], self._bufs[1 - self._cur]
        dst[:, : -self.dim] = src[:, self.dim :]
        dst[:, -self.dim :] = frame
        self._cur = 1 - self._cur
        return dst


def _us_per_step(stacks, frames, steps: int) -> float:
    t = time.perf_counter()
    for _ in range(steps):
        for stack, frame in zip(stacks, frames, strict=True):
            stack.push(frame)
    return (time.perf_counter() - t) / steps * 1e6


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", type=int, default=256)
    p.add_argument("--actor-frames", type=int, default=15)
    p.add_argument("--critic-frames", type=int, default=3)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--rounds", type=int, default=7)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    n = args.envs
    frames = [torch.randn(n, ACTOR_FRAME_DIM), torch.randn(n, CRITIC_FRAME_DIM)]
    shapes = [(args.actor_frames, ACTOR_FRAME_DIM), (args.critic_frames, CRITIC_FRAME_DIM)]
    window = [FrameStack(n, k, d, "cpu") for k, d in shapes]
    shift = [ShiftStack(n, k, d) for k, d in shapes]
    gen = torch.Generator().manual_seed(0)
    for _ in range(4 * args.actor_frames + 3):  # across the window's moves to the front
        for i, f in enumerate(frames):
            f.copy_(torch.randn(f.shape, generator=gen))
            window[i].push(f)
            shift[i].push(f)
    if not all(torch.equal(w.current, s.current) for w, s in zip(window, shift, strict=True)):
        raise SystemExit("the two stacks disagree: the benchmark would compare different work")
    times: dict[str, list[float]] = {"window": [], "shift": []}
    for _ in range(args.rounds):
        times["shift"].append(_us_per_step(shift, frames, args.steps))
        times["window"].append(_us_per_step(window, frames, args.steps))
    med = {k: statistics.median(v) for k, v in times.items()}
    (fa, da), (fc, dc) = shapes
    print(f"num_envs {n}, actor {fa} x {da}, critic {fc} x {dc}, {args.rounds} rounds of {args.steps} steps")
    for k, v in times.items():
        rounds = " ".join(f"{x:.0f}" for x in v)
        print(f"  {k:6s} median {med[k]:7.1f} us per step (actor + critic push), rounds {rounds}")
    print(f"  shift / window = {med['shift'] / med['window']:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
