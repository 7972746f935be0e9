"""Can the robot-and-capsule model run on MuJoCo Warp? A first look on Warp's CPU device (issue 21; not a test).

Puts the 2 ms model on `mujoco_warp` with 2 worlds, times the first step (kernel compilation) and 99 more, and
compares a free-floating 100-step trajectory and the sensors with native MuJoCo. Needs `pip install warp-lang
mujoco-warp==4.0.0` (not dependencies of astrostab yet).

    python benchmarks/warp_spike.py
"""

from __future__ import annotations

import sys
import time

import mujoco
import numpy as np

from astrostab.robot import load_model, nominal_qpos, resolve_index


def main() -> None:
    try:
        import mujoco_warp as mjw
        import warp as wp
    except ImportError as e:
        sys.exit(f"warp_spike: {e.name} is not installed (pip install warp-lang mujoco-warp==4.0.0)")
    wp.config.quiet = True
    m = load_model(timestep_s=0.002)
    idx = resolve_index(m)
    print("sensor types:", sorted(mujoco.mjtSensor(int(t)).name for t in set(m.sensor_type)))
    d = mujoco.MjData(m)
    d.qpos[:] = nominal_qpos(m, idx)
    d.qvel[0], d.qvel[4] = 0.1, 0.05  # drift and spin, touching nothing
    d.ctrl[:] = idx.joint_mid
    mujoco.mj_forward(m, d)
    with wp.ScopedDevice("cpu"):
        mw = mjw.put_model(m)
        dw = mjw.put_data(m, d, nworld=2)
        t = time.time()
        mjw.step(mw, dw)
        wp.synchronize()
        print(f"first step (kernel compilation): {time.time() - t:.1f} s")
        t = time.time()
        for _ in range(99):
            mjw.step(mw, dw)
        wp.synchronize()
        print(f"99 steps of 2 worlds: {time.time() - t:.2f} s")
        qpos, sens = dw.qpos.numpy()[0], dw.sensordata.numpy()[0]
    for _ in range(100):
        mujoco.mj_step(m, d)
    print(f"free float, 100 steps of 2 ms: max |qpos - native| {np.abs(qpos - d.qpos).max():.2e}, "
          f"max |sensordata - native| {np.abs(sens - d.sensordata).max():.2e}")


if __name__ == "__main__":
    main()
