"""``lgp-binpick view``: serve a cell, a problem and a saved motion in the browser (127.0.0.1).

    lgp-binpick view --cell panda_dual --problem centred --seed 0 --motion out/motion.npz --port 8080

Without ``--motion`` the cell and the problem's objects are shown at home. A motion file (written by
``bench motion``, ``clear`` or :func:`lgp_binpick.motion_file.save_motion`) is checked against the cell
before anything is served: another cell, another joint count, NaNs, or a problem other than the one asked
for is an error. ``--export FILE.html`` writes the recorded playback as one self-contained page (viser's
static client with the recording inlined) that opens without Python, and exits.
"""

from __future__ import annotations

import argparse
import sys
import time


def register(subparsers) -> None:
    p = subparsers.add_parser("view", help="serve a cell, problem and motion in the browser (viser)",
                              description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cell", default=None, help="cell name or file (default: the motion file's cell, else the problem's, else panda_dual)")
    p.add_argument("--problem", default=None, help="problem name, problem file (.toml) or .py file (default: the motion file's problem)")
    p.add_argument("--seed", type=int, default=None, help="problem seed (default: the motion file's seed, else 0)")
    p.add_argument("--motion", default=None, help="motion file (.npz) to play")
    p.add_argument("--labels", nargs="+", default=None, help="which trajectories of the motion file to show (at most two)")
    p.add_argument("--layout", choices=("side_by_side", "ghost"), default="side_by_side", help="two trajectories: side by side or as a ghost")
    p.add_argument("--spheres", choices=("none", "bounding"), default="none",
                   help="collision-sphere layer: none, or one bounding sphere per link mesh")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080; 0: any free port)")
    p.add_argument("--next-free-port", action="store_true", help="if the port is taken, use the next free one (announced)")
    p.add_argument("--export", default=None, metavar="FILE", help="write the playback to FILE (.html or .viser) and exit")
    p.add_argument("--fps", type=float, default=20.0, help="frames per second of the exported playback")
    p.add_argument("--serve-seconds", type=float, default=0.0, help="stop serving after this many seconds (0: until Ctrl+C)")
    p.set_defaults(func=run)


def run(args) -> int:
    from lgp_binpick import viz
    from lgp_binpick.errors import InvalidInputError
    from lgp_binpick.motion_file import MotionFileError, load_motion
    from lgp_binpick.problem_catalog import load_problem
    from lgp_binpick.workcell import Workcell

    record = load_motion(args.motion) if args.motion else None
    problem_name = args.problem or (record.problem if record and record.problem else None)
    seed = args.seed if args.seed is not None else (record.seed if record else 0)
    own = None  # a problem (file) given without a cell brings its own cell
    if args.cell is None and record is None and problem_name:
        own = load_problem(problem_name, seed)
    cell = args.cell or (record.cell if record else (own.cell if own is not None else "panda_dual"))
    workcell = Workcell.load(cell)
    if record is not None:
        record.validate(workcell, where=str(args.motion))
    if record is not None and args.problem and record.problem and args.problem != record.problem:
        raise MotionFileError(f"{args.motion}: recorded on problem {record.problem!r}, not {args.problem!r}")
    if record is not None and args.seed is not None and record.problem and args.seed != record.seed:
        raise MotionFileError(f"{args.motion}: recorded with seed {record.seed}, not {args.seed}")
    problem = own or (load_problem(problem_name, seed, cell=workcell.spec) if problem_name else None)
    trajectories = None
    if record is not None:
        labels = args.labels or record.labels[:2]
        if len(labels) > 2:
            raise InvalidInputError(f"--labels: at most two trajectories side by side, got {labels}")
        trajectories = [(lab, record.trajectory(lab)) for lab in labels]
    spheres = viz.link_bounding_spheres(workcell) if args.spheres == "bounding" else None
    requested = args.port
    viewer = viz.Viewer(workcell, problem, trajectories, layout=args.layout, spheres=spheres,
                        q_rest=None if record is None else record.q_rest, host=args.host, port=args.port,
                        next_free_port=args.next_free_port)
    try:
        if args.export:
            path = viewer.export(args.export, fps=args.fps)
            print(f"wrote {path} (open it in a browser; no Python needed)")
            return 0
        if requested not in (0, viewer.port):
            print(f"port {requested} is in use; serving on the next free port {viewer.port}", file=sys.stderr)
        print(f"viewer of {workcell.name}" + (f" / {problem.name} seed {problem.seed}" if problem else "")
              + f" at {viewer.url}  (Ctrl+C to stop)", flush=True)
        t0 = time.monotonic()
        try:
            while args.serve_seconds <= 0 or time.monotonic() - t0 < args.serve_seconds:
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
        return 0
    finally:
        viewer.close()
