"""Opt-in (`env.compile_mdp`): the step's MDP maths compiled by TorchInductor into a few fused CPU loops.

Eager torch spends ~5 us dispatching each of the ~150 small ops of a step on (N, <100) tensors, far more
than their arithmetic. TorchInductor fuses them into a handful of C++ loops. `torch.compile` would add
dynamo's frame and guard overhead (~40 us per call on the 2-core development machine, measured in
benchmarks/README.md), so each part is traced once with `make_fx` over the env's own tensors and compiled
by inductor directly: a call is then one generated function over the same buffers (~10 us).

The traced functions are the env's eager methods themselves (one source of truth for the maths). Every
tensor the env owns (its attributes, its MdpState fields, the simulator's views) is passed to `make_fx`
as a graph input. make_fx runs the function on those very objects and tracks tensors by identity, so
whichever path the code reaches a buffer by (an attribute, a functools.partial), it is recorded as that
input, and the compiled part reads and writes exactly those buffers on every call. Tensors outside the
list (index tables, module-level constants) are baked in as constants; none of them is ever written.
The env's tensors must therefore never be re-bound, only written in place; `CompiledPart` checks that
they are still the objects it was compiled for. Results match the eager path to float32 rounding, not
bitwise: inductor orders reductions its own way.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import torch
from torch.fx.experimental.proxy_tensor import make_fx

Slot = tuple[object, str]


def tensor_slots(env: Any) -> list[Slot]:
    """Every (owner, attribute) holding a tensor the MDP maths may read or write, each tensor once."""
    owners: list[tuple[object, list[str]]] = [
        (env, [k for k, v in vars(env).items() if isinstance(v, torch.Tensor)]),
        (env.state, [f.name for f in dataclasses.fields(env.state)]),
        (env.sim, ["qpos", "qvel", "sensordata", "diverged"]),
    ]
    slots, seen = [], set()
    for owner, names in owners:
        for name in names:
            t = getattr(owner, name)
            if id(t) not in seen:
                seen.add(id(t))
                slots.append((owner, name))
    return slots


class CompiledPart:
    """`fn()` (no arguments, reads and writes env tensors) as one inductor-compiled call."""

    def __init__(self, env: Any, fn: Callable[[], Any], name: str):
        self.name = name
        self._env, self._holders = env, (env.state, env.sim)
        self._slots = tensor_slots(env)
        self._tensors = [getattr(owner, attr) for owner, attr in self._slots]
        _check_no_shared_storage(env.sim, self._slots, self._tensors)

        def traced(*tensors):  # the env's own tensors (make_fx passes the same objects): fn reads them as usual
            return fn()

        # make_fx runs the function on the real tensors while it records it: the env must not see that step
        saved = [t.clone() for t in self._tensors]
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # the generated loops run single-threaded beside MuJoCo's rollout threads
        try:
            with torch.no_grad():
                graph = make_fx(traced)(*self._tensors)
                self._compiled = torch._inductor.compile(graph, list(self._tensors), options={"cpp.threads": 1})
                for t, v in zip(self._tensors, saved, strict=True):
                    t.copy_(v)
        finally:
            torch.set_num_threads(threads)

    def __call__(self) -> Any:
        return self._compiled(*self._tensors)

    def check_bindings(self) -> None:
        """Fail loudly if an env tensor was re-bound since compilation (the compiled code would miss it)."""
        if self._env.state is not self._holders[0] or self._env.sim is not self._holders[1]:
            raise RuntimeError(f"compiled MDP part '{self.name}': env.state or env.sim was replaced after compilation")
        for (owner, attr), t in zip(self._slots, self._tensors, strict=True):
            if getattr(owner, attr) is not t:
                raise RuntimeError(
                    f"compiled MDP part '{self.name}': tensor '{type(owner).__name__}.{attr}' was replaced after "
                    "compilation; env tensors must be written in place (env.compile_mdp=true)"
                )


def _check_no_shared_storage(sim: object, slots: list[Slot], tensors: list[torch.Tensor]) -> None:
    """Traced inputs are independent tensors; two env buffers sharing memory would be traced as unrelated.
    The simulator's qpos and qvel are views of one state array, read only by the MDP: allowed."""
    by_ptr: dict[int, str] = {}
    for (owner, attr), t in zip(slots, tensors, strict=True):
        if (owner is sim and attr in ("qpos", "qvel")) or t.numel() == 0:
            continue
        ptr = t.untyped_storage().data_ptr()
        name = f"{type(owner).__name__}.{attr}"
        if ptr in by_ptr:
            raise RuntimeError(f"env.compile_mdp: '{name}' shares memory with '{by_ptr[ptr]}'")
        by_ptr[ptr] = name
