"""The runner of an experiment: its episodes in worker processes or on Ray, its output folder, the journal
that ``--resume`` continues, and the files it writes (results.json, episodes.json, fingerprints.txt, plots,
table.md).

Each episode is plain data (a *spec*, :func:`episode_spec`) run by :func:`run_episode` in a worker: the
problem of the spec's bin, the loop's configuration, and the seed :func:`~lgp_binpick.seeds.episode_seed`
of its bin and trial, so that an episode is the same wherever it runs. ``fingerprints.txt`` holds one line
per episode (:data:`FINGERPRINTS`): two runs made the same episodes if ``diff`` finds no difference.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.experiments.registry import PAPER, Arm, experiment_arms
from lgp_binpick.experiments.report import experiment_table, plot_experiment
from lgp_binpick.experiments.stats import by_key, summarise_experiment
from lgp_binpick.seeds import episode_seed

log = logging.getLogger(__name__)


#: per worker process: each cell's workcell and its planning checkers by (arm, wall) margin
_WORKCELLS: dict = {}


#: The journal of the episodes an experiment has finished, under its ``--out`` (``--resume`` reads it).
JOURNAL = "episodes.partial.jsonl"

#: one line per episode, ``key bin trial fingerprint`` (:meth:`~lgp_binpick.loop.records.EpisodeRecord.fingerprint`):
#: two runs of an experiment made the same episodes if ``diff`` finds no difference between their files
FINGERPRINTS = "fingerprints.txt"

#: the resolved config of every arm, with the presets and overrides that made it (:func:`write_config`): what
#: produced the run's results
CONFIG = "config.json"

#: the files an experiment writes under its ``--out`` (:func:`write_results`, :func:`~lgp_binpick.experiments.report.plot_experiment`, the journal): a
#: fresh run refuses a folder that holds any of them, or clears them with ``--force``
OUTPUTS = ("results.json", "episodes.json", FINGERPRINTS, CONFIG, "table.md", "picks.png", "robot_usage.png",
           "cycle_ms.png", JOURNAL)


class ExperimentInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`experiment`: ``done`` of ``total`` episodes are in the journal (``--resume`` runs
    the rest); the worker processes have been stopped."""

    def __init__(self, done: int, total: int):
        self.done, self.total = done, total
        super().__init__(f"interrupted after {done} of {total} episodes; rerun with --resume")


def run_episode(spec: dict) -> dict:
    """One episode from a plain-data spec (:func:`episode_spec`; runs in a worker process or a Ray task);
    returns its record."""
    from lgp_binpick.errors import ProblemError
    from lgp_binpick.loop.config import PipelineConfig
    from lgp_binpick.loop.pipeline import Pipeline
    from lgp_binpick.problem_catalog import load_sized_problem
    from lgp_binpick.workcell import Workcell

    try:
        problem = load_sized_problem(spec["problem"], spec["bin"], spec.get("cell"), spec.get("objects"), spec.get("n_objects"),
                                     **dict(spec.get("params", ())))
    except ProblemError as exc:  # a seed whose objects cannot be placed: recorded, left out of the statistics
        return {"key": spec["key"], "bin": spec["bin"], "trial": spec["trial"], "error": str(exc)}
    cfg = PipelineConfig.from_dict(spec["config"])
    name = problem.cell.name
    if name not in _WORKCELLS:
        _WORKCELLS[name] = (Workcell.load(problem.cell), {})
    w, checkers = _WORKCELLS[name]
    margins = (cfg.motion.arm_margin, cfg.motion.wall_margin)
    if margins not in checkers:
        from lgp_binpick.motion.checkers import planning_checker

        checkers[margins] = planning_checker(w, *margins)
    chk = checkers[margins]
    rec = Pipeline(problem, cfg, episode_seed(spec["bin"], spec["trial"]), workcell=w, checker=chk).run()
    d = rec.to_dict()
    d.update(key=spec["key"], bin=spec["bin"], trial=spec["trial"], n_arms=w.n_arms)
    return d


#: the experiment command's own default, below every preset: the oracle's grasps (the task and motion
#: levels measured alone; ``--grasps detector``, ``--preset paper`` or ``--preset default`` change it)
COMMAND_DEFAULTS: dict[str, str] = {"perception.grasps": "oracle"}



def arm_config(arm: Arm, args: argparse.Namespace | None = None):
    """The loop's config of ``arm`` (a :class:`~lgp_binpick.loop.config.PipelineConfig`) under the command's
    options ``args``, built in layers, each winning over the ones before:

    1. the library's defaults with :data:`COMMAND_DEFAULTS`;
    2. the presets of ``args.presets`` (``--preset``, in order);
    3. the arm's own: its presets (``quality/stagger`` -> ``stagger``), policy and round limit;
    4. the options ``--grasps``, ``--planner``, ``--executor``, ``--max-rounds`` where given,
       ``--tilt-grasps`` where set, ``--threads``/``--dtype`` where not at their defaults (1, fp32);
    5. the overrides of ``args.set`` (``--set PATH=VALUE``), but ``task.policy``, which chose the arm
       (:func:`selected_policies`).

    Raises:
        UnknownNameError: an unknown preset.
        InvalidInputError: an unknown config path or a bad value.
    """
    from lgp_binpick.experiments.presets import option_overrides, resolve_config
    from lgp_binpick.loop.config import PipelineConfig

    overrides = dict(getattr(args, "set", None) or {})
    overrides.pop("task.policy", None)  # it chose the arm (selected_policies), whose policy it is
    cfg = resolve_config(getattr(args, "presets", None) or (), base=PipelineConfig().with_overrides(COMMAND_DEFAULTS))
    own: dict[str, object] = {"task.policy": arm.policy}
    if arm.max_rounds is not None:
        own["max_rounds"] = arm.max_rounds
    cfg = resolve_config(arm.presets, own, base=cfg)
    options = option_overrides(args)
    return cfg.with_overrides(options).with_overrides(overrides)


def episode_spec(arm: Arm, bin_seed: int, trial: int, args: argparse.Namespace | None = None, config=None) -> dict:
    """The plain-data spec of one episode of ``arm`` (:func:`run_episode`): its problem (``--cell``,
    ``--objects``, ``--n-objects`` of ``args``), bin and trial, and the loop's config as data (``config``,
    default :func:`arm_config` of ``args``)."""
    cfg = arm_config(arm, args) if config is None else config
    return {"key": arm.key, "problem": arm.problem, "bin": bin_seed, "trial": trial, "params": list(arm.params),
            "cell": getattr(args, "cell", None), "objects": getattr(args, "objects", None),
            "n_objects": getattr(args, "n_objects", None), "config": cfg.to_dict()}


def selected_policies(args: argparse.Namespace | None) -> list[str] | None:
    """The arms ``args`` chooses instead of the experiment's own: ``--policies P1,P2``, or ``--set
    task.policy=P`` (one arm, policy ``P``, which may carry presets after it); None: the experiment's own.

    Raises:
        InvalidInputError: both given.
    """
    policies = getattr(args, "policies", None)
    chosen = (getattr(args, "set", None) or {}).get("task.policy")
    if chosen is None:
        return policies
    if policies:
        raise InvalidInputError(f"--set task.policy={chosen} and --policies {','.join(policies)} both choose the arms' "
                                "policies: give one of them")
    return [str(chosen)]


def arm_configs(name: str, args: argparse.Namespace) -> dict:
    """Each arm's config of experiment ``name`` under ``args`` (:func:`arm_config`), by the arm's key."""
    return {arm.key: arm_config(arm, args) for arm in experiment_arms(name, selected_policies(args))}


def episode_specs(name: str, bins: int, trials: int, args: argparse.Namespace) -> list[dict]:
    """The specs of every episode of experiment ``name``: each arm, bins ``0 .. bins-1``, trials ``0 .. trials-1``."""
    arms = experiment_arms(name, selected_policies(args))
    configs = {arm.key: arm_config(arm, args) for arm in arms}
    return [episode_spec(arm, b, t, args, configs[arm.key]) for arm in arms for b in range(bins) for t in range(trials)]


def _spec_id(spec: dict) -> str:
    """A spec's identity in a journal (its plain data, keys sorted)."""
    return json.dumps(spec, sort_keys=True)


def read_journal(path: Path) -> dict[str, dict]:
    """The records of a journal that :func:`run_episodes` wrote, by spec identity. A line that does not
    parse (the last one, when a run was killed while writing it) is skipped with a warning."""
    done: dict[str, dict] = {}
    if not path.exists():
        return done
    for n, line in enumerate(path.read_text().splitlines(), 1):
        try:
            entry = json.loads(line)
            done[_spec_id(entry["spec"])] = entry["record"]
        except (json.JSONDecodeError, KeyError, TypeError):
            log.warning("%s:%d: not a journal entry, skipped (a run killed while writing it?)", path, n)
    return done


def run_episodes(specs: list[dict], workers: int = 1, ray: str | None = None, progress: bool = True,
                 journal: Path | None = None, done: dict[str, dict] | None = None) -> list[dict]:
    """Run episodes in ``workers`` processes (1: in this process), or as Ray tasks when ``ray`` is given
    (``local``: a local Ray instance; ``auto``: the running cluster, else a local instance; or an address).
    Records come back in the order of ``specs``, as JSON gives them back (tuples as lists, keys as strings).

    With ``journal`` (a JSON-lines file), every finished episode is appended to it at once as ``{"spec",
    "record"}``, and the specs it already holds are not run again but take its records: an interrupted
    experiment resumes where it stopped (``experiment ... --resume``). ``done``: the journal as
    :func:`read_journal` gives it, if the caller has read it already."""
    if done is None:
        done = read_journal(journal) if journal is not None else {}
    out: list[dict | None] = [done.get(_spec_id(s)) for s in specs]
    todo = [i for i, r in enumerate(out) if r is None]
    if journal is not None and len(todo) < len(specs):
        log.info("%s: %d of %d episodes already run", journal, len(specs) - len(todo), len(specs))
    torn = False
    if journal is not None and journal.exists() and journal.stat().st_size:
        with open(journal, "rb") as f:
            f.seek(-1, os.SEEK_END)
            torn = f.read(1) != b"\n"
    jf = None if journal is None else open(journal, "a")  # noqa: SIM115 - closed below
    if torn:
        jf.write("\n")  # after a torn last line (a killed run), the next entry starts a line of its own
    try:
        if todo:  # all in the journal: nothing to start (a Ray instance, a process pool) for
            _run_todo(specs, todo, out, workers, ray, progress, jf)
    finally:
        if jf is not None:
            jf.close()
    return out  # type: ignore[return-value]


def _run_todo(specs: list[dict], todo: list[int], out: list, workers: int, ray: str | None, progress: bool, jf) -> None:
    """Run ``specs[i]`` for ``i`` in ``todo`` into ``out[i]``, each record appended to the open journal
    ``jf`` (None: none) as it finishes. On Ctrl-C (or any error) a process pool's workers are stopped at
    once (:func:`_stop_pool`) and the exception goes on; the finished episodes are in the journal."""
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc="episodes", unit="ep", file=sys.stderr)

    def finished(i: int, rec: dict) -> None:
        line = json.dumps({"spec": specs[i], "record": rec})
        out[i] = json.loads(line)["record"]  # as episodes.json and a journal hold it (tuples as lists...)
        if jf is not None:
            jf.write(line + "\n")
            jf.flush()
        if bar is not None:
            bar.update(1)

    try:
        if ray is not None:
            _run_ray(specs, todo, workers, ray, finished)
        elif workers <= 1:
            for i in todo:
                finished(i, run_episode(specs[i]))
        else:
            from concurrent.futures import as_completed

            # the workers ignore Ctrl-C (a terminal sends it to every process of the group): the parent stops them
            ex = ProcessPoolExecutor(max_workers=workers, initializer=signal.signal,
                                     initargs=(signal.SIGINT, signal.SIG_IGN))
            try:
                futs = {ex.submit(run_episode, specs[i]): i for i in todo}
                for f in as_completed(futs):
                    finished(futs[f], f.result())
            except BaseException:
                _stop_pool(ex)
                raise
            ex.shutdown()
    finally:
        if bar is not None:
            bar.close()


def _run_ray(specs: list[dict], todo: list[int], workers: int, ray: str, finished) -> None:
    """Run ``specs[i]`` for ``i`` in ``todo`` as Ray tasks, ``finished(i, record)`` as each ends."""
    import ray as _ray

    started = False
    if not _ray.is_initialized():
        started = True
        if ray == "local":
            _ray.init(num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False)
        elif ray == "auto":
            try:
                _ray.init(address="auto", log_to_driver=False)
            except ConnectionError:
                _ray.init(num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False)
        else:
            _ray.init(address=ray, log_to_driver=False)
    task = _ray.remote(run_episode)
    refs = {task.remote(specs[i]): i for i in todo}
    pending = list(refs)
    while pending:
        ready, pending = _ray.wait(pending, num_returns=1)
        for r in ready:
            finished(refs[r], _ray.get(r))
    if started:
        _ray.shutdown()


def _stop_pool(ex: ProcessPoolExecutor) -> None:
    """Cancel the pool's queued episodes and end its worker processes now, without waiting for the running
    episodes to finish (an interrupted or failed run)."""
    procs = list((getattr(ex, "_processes", None) or {}).values())  # terminate_workers() from Python 3.14
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=10)
    # the pool's manager thread closes its wake-up pipe as it ends; the interpreter's exit hook writes to that
    # pipe unless it is closed, so an exit racing the thread printed "Bad file descriptor" (a traceback
    # after the one-line message): let the thread end first
    manager = getattr(ex, "_executor_manager_thread", None)
    if manager is not None:
        manager.join(timeout=10)


def experiment(name: str, bins: int, trials: int, out: Path, args: argparse.Namespace, workers: int = 1,
               ray: str | None = None, progress: bool = True) -> dict:
    """Run experiment ``name`` and write its outputs under ``out``; returns results.json's content.

    ``args.resume``: take the episodes ``out``'s journal holds and run the rest (an error if it holds none).
    Otherwise the run is fresh: a folder that holds an earlier run's outputs (:data:`OUTPUTS`) is refused,
    or, with ``args.force``, cleared of them first.

    Raises:
        InvalidInputError: ``bins``, ``trials`` or ``workers`` below 1, an episode setting out of range
            (:func:`check_episode_args`), ``out`` not a folder, or an ``out`` that does not suit the run.
        ExperimentInterrupted: Ctrl-C; the finished episodes are in the journal, the workers stopped.
    """
    for option, v in (("--bins", bins), ("--trials", trials), ("--workers", workers)):
        if v < 1:
            raise InvalidInputError(f"{option} must be an integer >= 1, got {v}")
    check_episode_args(args)
    specs = episode_specs(name, bins, trials, args)
    journal = prepare_out(out, bool(getattr(args, "resume", False)), bool(getattr(args, "force", False)))
    configs = {s["key"]: s["config"] for s in specs}
    presets, overrides = list(getattr(args, "presets", None) or ()), dict(getattr(args, "set", None) or {})
    write_config(out, presets, overrides, configs)
    done = read_journal(journal)
    ids = {_spec_id(s) for s in specs}
    resumed = len(ids & set(done))
    t0 = time.perf_counter()
    try:
        eps = run_episodes(specs, workers, ray, progress, journal=journal, done=done)
    except KeyboardInterrupt as exc:
        raise ExperimentInterrupted(len(ids & set(read_journal(journal))), len(ids)) from exc
    wall = time.perf_counter() - t0
    first = next(iter(configs.values()))
    meta = {"experiment": name, "bins": bins, "trials": trials, "n_objects": getattr(args, "n_objects", None),
            "grasps": first["perception"]["grasps"], "planner": first["motion"]["planner"],
            "tilt_grasps": bool(getattr(args, "tilt_grasps", False)),
            "presets": presets, "set": overrides,
            "threads": getattr(args, "threads", 1), "dtype": getattr(args, "dtype", "fp32"),
            "executor": sorted({e["executor"] for e in eps if "error" not in e}), "workers": workers, "ray": ray,
            "policies": [a.key for a in experiment_arms(name, selected_policies(args))],
            "wall_s": round(wall, 1), "resumed_episodes": resumed}
    return write_results(name, eps, meta, out)


def write_config(out: Path, presets: list[str], overrides: dict[str, str], configs: dict[str, dict]) -> None:
    """``out/config.json`` (:data:`CONFIG`): the run's ``--preset`` names and ``--set`` overrides, and each
    arm's resolved config (:meth:`~lgp_binpick.loop.config.PipelineConfig.to_dict`) by its key."""
    (out / CONFIG).write_text(json.dumps({"presets": presets, "set": overrides, "arms": configs}, indent=1) + "\n")


def check_episode_args(args: argparse.Namespace) -> None:
    """Raise :class:`InvalidInputError` for episode options of ``args`` that no episode could run with
    (``--max-rounds`` or ``--n-objects`` below 1, ``--threads`` below 1, an unknown ``--dtype``), before any
    episode starts: in a worker the error would come only once the pool runs."""
    from lgp_binpick.perception import check_torch_settings

    for option, attr in (("--max-rounds", "max_rounds"), ("--n-objects", "n_objects")):
        v = getattr(args, attr, None)
        if v is not None and v < 1:
            raise InvalidInputError(f"{option} must be an integer >= 1, got {v}")
    check_torch_settings(getattr(args, "threads", 1), getattr(args, "dtype", "fp32"))


def prepare_out(out: Path, resume: bool, force: bool) -> Path:
    """Make ``out`` ready for a run and return its journal's path.

    With ``resume`` the journal must exist. Without it the run is fresh: the files of :data:`OUTPUTS` that
    ``out`` holds (an earlier run's results, plots or journal) are removed with ``force`` and refused
    without it, so that no earlier run's results end up beside the new ones. Other files are left alone.

    Raises:
        InvalidInputError: ``out`` is a file, cannot be made, holds no journal to resume, or holds an
            earlier run's outputs (without ``force``); ``resume`` and ``force`` both given.
    """
    if resume and force:
        raise InvalidInputError("--resume continues the journal in --out and --force clears it: give one of them")
    if out.exists() and not out.is_dir():
        raise InvalidInputError(f"--out {out} is a file, not a folder: name a folder (it is made if missing)")
    journal = out / JOURNAL
    if resume:
        if not journal.is_file():
            raise InvalidInputError(f"--resume: {out} holds no journal ({JOURNAL}) of an earlier run to resume; "
                                    "run without --resume to start afresh")
        return journal
    old = [f for f in OUTPUTS if (out / f).exists()]
    if old and not force:
        hint = ", --resume to run the rest of its episodes" if JOURNAL in old else ""
        raise InvalidInputError(f"--out {out} holds an earlier run's outputs ({', '.join(old)}): pass --force to "
                                f"clear them{hint}, or name another folder")
    for f in old:
        (out / f).unlink()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidInputError(f"--out {out}: cannot make the folder ({exc.strerror})") from exc
    return journal


def fingerprints(eps: list[dict]) -> str:
    """The :data:`FINGERPRINTS` file of episode records ``eps`` (sorted; an episode that could not be set up
    shows ``error``)."""
    rows = sorted((str(e["key"]), int(e["bin"]), int(e["trial"]), e.get("fingerprint", "error")) for e in eps)
    return "".join(f"{k} {b} {t} {f}\n" for k, b, t, f in rows)


def write_results(name: str, eps: list[dict], meta: dict, out: Path) -> dict:
    """Summarise the episode records ``eps`` of experiment ``name`` and write results.json, episodes.json,
    fingerprints.txt, the plots and table.md under ``out``; returns results.json's content."""
    pol = summarise_experiment(name, eps, int(meta["bins"]))
    errors = [e for e in eps if "error" in e]
    meta = dict(meta, skipped_episodes=[(e["key"], e["bin"], e["trial"], e["error"]) for e in errors])
    results = {"meta": meta, "policies": pol, "paper": PAPER.get(name, {})}
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    (out / "episodes.json").write_text(json.dumps(eps))
    (out / FINGERPRINTS).write_text(fingerprints(eps))
    results["meta"]["plots"] = plot_experiment(name, by_key(eps), out)
    (out / "table.md").write_text(experiment_table(name, results, meta))
    (out / "results.json").write_text(json.dumps(results, indent=1))
    return results


def resummarise(name: str, source: Path, out: Path) -> dict:
    """Write the outputs of experiment ``name`` again from the records of an earlier run in ``source``
    (its episodes.json and results.json), e.g. after the statistics gained a column; nothing is re-run."""
    try:
        eps = json.loads((source / "episodes.json").read_text())
        meta = json.loads((source / "results.json").read_text())["meta"]
    except FileNotFoundError as exc:
        raise InvalidInputError(f"--from-episodes {source}: no {Path(exc.filename).name} there (the folder of an "
                                f"earlier `lgp-binpick experiment ... --out DIR`)") from exc
    except (json.JSONDecodeError, KeyError) as exc:
        raise InvalidInputError(f"--from-episodes {source}: malformed episodes.json or results.json ({exc})") from exc
    if meta.get("experiment") != name:
        raise InvalidInputError(f"--from-episodes {source} holds experiment {meta.get('experiment')!r}, not {name!r}")
    for k in ("plots", "skipped_episodes"):
        meta.pop(k, None)
    out.mkdir(parents=True, exist_ok=True)
    if (source / CONFIG).is_file() and (source / CONFIG).resolve() != (out / CONFIG).resolve():
        (out / CONFIG).write_text((source / CONFIG).read_text())
    return write_results(name, eps, meta, out)
