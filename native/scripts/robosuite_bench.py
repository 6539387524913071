#!/usr/bin/env python3
"""Step-rate benchmark of a robosuite/MuJoCo environment.

This is the robosuite side of the `regen bench sim` comparison: it measures how
many `env.step` calls per second a stock robosuite task manages on the same
machine, so the number can be put side by side with ReGen's own xArm7 tabletop
simulator.

Setup (kept outside the repository, e.g. in /work/robosuite-venv):

    python3 -m venv /work/robosuite-venv
    /work/robosuite-venv/bin/pip install "mujoco==3.3.7" "robosuite==1.5.2"
    apt-get install -y libosmesa6          # or libegl1 libegl-mesa0 libgl1-mesa-dri

Pin mujoco: with the unpinned latest (mujoco 4.0.1) robosuite 1.5.2 fails in
env construction (AssertionError in binding_utils.get_joint_qpos_addr);
mujoco 3.3.7 works.

Offscreen rendering on a machine without a GPU needs a software GL backend,
chosen with MUJOCO_GL before MuJoCo is imported:

    MUJOCO_GL=egl    python native/scripts/robosuite_bench.py --json
    MUJOCO_GL=osmesa python native/scripts/robosuite_bench.py --json
    python native/scripts/robosuite_bench.py --no-render --json   # physics only

What is timed: the env is built with a Panda robot, the OSC_POSE arm controller
(robosuite 1.5: the BASIC composite controller; 1.4: OSC_POSE), control_freq=20,
camera observations at --res x --res for each of --cameras (unless --no-render),
and ignore_done=True with a large horizon so no reset happens mid-run. After a
reset and 10 warm-up steps, --steps calls of env.step with uniform random
actions in [-1, 1] (seeded numpy) are timed with a monotonic clock. Each
env.step includes the controller, the physics substeps (control_freq=20 means
25 substeps at MuJoCo's 2 ms timestep) and, with rendering, one offscreen
render per camera.

The result is printed as one JSON line (with --json) or as a short text line;
"cameras" is the number of cameras rendered per step (0 with --no-render).
Software rendering (llvmpipe) dominates the rendered step time and is very
sensitive to other load on the machine, so pin the run to one core (taskset -c N)
and note what else was running when quoting a number.
"""

import argparse
import json
import os
import sys
import time


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="Lift", help="robosuite task, e.g. Lift, PickPlaceCan, Stack")
    p.add_argument("--res", type=int, default=128, help="camera height and width in pixels")
    p.add_argument("--steps", type=int, default=300, help="number of timed env.step calls")
    p.add_argument(
        "--cameras",
        default="agentview,robot0_eye_in_hand",
        help="comma-separated camera names rendered each step",
    )
    p.add_argument("--no-render", action="store_true", help="physics only: no offscreen renderer, no camera obs")
    p.add_argument("--warmup", type=int, default=10, help="untimed steps after reset")
    p.add_argument("--seed", type=int, default=0, help="numpy seed for the random actions")
    p.add_argument("--json", action="store_true", help="print the result as one JSON line")
    return p.parse_args(argv)


def controller_config(suite):
    """OSC_POSE arm control for the installed robosuite version."""
    try:  # robosuite >= 1.5
        from robosuite.controllers import load_composite_controller_config

        return load_composite_controller_config(controller="BASIC")
    except ImportError:  # robosuite 1.4.x
        return suite.load_controller_config(default_controller="OSC_POSE")


def main(argv=None):
    args = parse_args(argv)
    render = not args.no_render
    cameras = [c.strip() for c in args.cameras.split(",") if c.strip()]

    import numpy as np
    import mujoco
    import robosuite as suite

    env = suite.make(
        args.env,
        robots="Panda",
        controller_configs=controller_config(suite),
        control_freq=20,
        horizon=10000,
        ignore_done=True,
        has_renderer=False,
        has_offscreen_renderer=render,
        use_camera_obs=render,
        use_object_obs=True,
        camera_names=cameras if render else "agentview",
        camera_heights=args.res,
        camera_widths=args.res,
        reward_shaping=True,
    )

    rng = np.random.default_rng(args.seed)
    low, high = env.action_spec
    low = np.maximum(low, -1.0)
    high = np.minimum(high, 1.0)

    def step():
        _obs, _reward, done, _info = env.step(rng.uniform(low, high))
        if done:  # not expected with ignore_done=True, but keep the run going
            env.reset()

    obs = env.reset()
    if render:
        for cam in cameras:
            image = obs[cam + "_image"]
            assert image.shape[:2] == (args.res, args.res), (cam, image.shape)

    for _ in range(args.warmup):
        step()

    start = time.perf_counter()
    for _ in range(args.steps):
        step()
    elapsed = time.perf_counter() - start
    env.close()

    result = {
        "env": args.env,
        "res": args.res,
        "cameras": len(cameras) if render else 0,
        "steps": args.steps,
        "seconds": round(elapsed, 4),
        "steps_per_s": round(args.steps / elapsed, 2),
        "render": render,
        "robosuite": suite.__version__,
        "mujoco": mujoco.__version__,
        "mujoco_gl": os.environ.get("MUJOCO_GL", "") if render else None,
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"{result['env']}: {result['steps_per_s']} steps/s over {args.steps} steps "
            f"(render={render}, cameras={result['cameras']}, res={args.res}, "
            f"robosuite {result['robosuite']}, mujoco {result['mujoco']}, MUJOCO_GL={result['mujoco_gl']})"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
