"""``lgp-binpick bench sim``: how fast the MuJoCo cell simulates, and (optionally) grasp success rates.

Output (JSON on stdout): ``{"cell", "objects", "realtime_factor", "steps_per_s"}``. Both are per CPU second
of this (single-threaded) process, i.e. the speed on one core whatever else the machine runs;
``realtime_factor_wall`` and ``steps_per_s_wall`` give the wall-clock figures. Plus, with
``--grasp-trials N``, ``"grasp_success"``: per object kind, the fraction of N single-object pick rounds
(settled in the bin at a random yaw, top-down grasp, lift, drop) that the simulator confirmed.
"""

from __future__ import annotations

import argparse
import sys
import time

from lgp_binpick.commands.common import print_json


def register(sub) -> None:
    from lgp_binpick.commands.common import add_cell_argument, add_problem_arguments

    p = sub.add_parser(
        "sim", help="simulation speed (real-time factor) of a settled cell, grasp success rates"
    )
    add_cell_argument(p, default=None)
    add_problem_arguments(p)
    p.add_argument("--seconds", type=float, default=5.0, help="simulated time to measure [s]")
    p.add_argument(
        "--moving", action="store_true", help="arms track a motion while simulating (default: hold)"
    )
    p.add_argument("--grasp-trials", type=int, default=0, help="single-object pick rounds per object kind")
    p.add_argument("--json", action="store_true", help="print JSON (the only output format)")
    p.set_defaults(func=run)


def _speed(args) -> dict:
    import mujoco
    import numpy as np

    from lgp_binpick.problem_catalog import load_problem
    from lgp_binpick.sim.executor import Executor
    from lgp_binpick.sim.settle import settle
    from lgp_binpick.sim.simple_plan import quintic

    problem = settle(load_problem(args.problem, args.seed, cell=args.cell, objects_dir=args.objects)).problem
    ex = Executor.from_problem(problem)
    m, d = ex.scene.model, ex.scene.data
    n = max(1, int(round(args.seconds / m.opt.timestep)))
    if args.moving:
        q0 = ex.scene.arm_q()
        q1 = q0 + 0.3 * np.sin(np.arange(q0.size))
        traj = quintic(q0, q1, args.seconds, 50, tuple(range(ex.scene.n_arms)))
        c0, t0 = time.process_time(), time.perf_counter()
        ex.track(traj)
        cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    else:
        c0, t0 = time.process_time(), time.perf_counter()
        for _ in range(n):
            mujoco.mj_step(m, d)
        cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    return {
        "cell": problem.cell.name,
        "objects": len(problem.objects),
        "realtime_factor": round(n * m.opt.timestep / cpu, 2),
        "steps_per_s": round(n / cpu, 1),
        "realtime_factor_wall": round(n * m.opt.timestep / wall, 2),
        "steps_per_s_wall": round(n / wall, 1),
        "timestep_s": m.opt.timestep,
        "simulated_s": round(n * m.opt.timestep, 3),
        "mode": "tracking" if args.moving else "holding",
    }


def _grasp_trials(args) -> dict:
    from lgp_binpick.cell import load_cell
    from lgp_binpick.objects import object_library
    from lgp_binpick.sim.executor import Executor
    from lgp_binpick.sim.settle import single_object_problem
    from lgp_binpick.sim.simple_plan import choose_grasp, simple_pick_round
    from lgp_binpick.workcell import Workcell

    cell = load_cell(args.cell)
    wc = Workcell(cell)
    lib = object_library(args.objects)
    out = {}
    for kind in sorted(lib):
        wins = 0
        for seed in range(args.grasp_trials):
            p = single_object_problem(cell, kind, lib, seed)
            ex = Executor.from_problem(p)
            gw = choose_grasp(ex.scene, p.grasps())
            if gw is None:
                continue
            r = simple_pick_round(wc, {0: gw[0]}, widths={0: gw[1]})
            if r.success:
                wins += int(ex.execute(r.plan).arms[0].success)
            print(f"{kind} trial {seed}: {wins}/{seed + 1}", file=sys.stderr)
        out[kind] = round(wins / args.grasp_trials, 3)
    return out


def run(args: argparse.Namespace) -> int:
    res = _speed(args)
    if args.grasp_trials > 0:
        res["grasp_trials"] = args.grasp_trials
        res["grasp_success"] = _grasp_trials(args)
    print_json(res)
    return 0
