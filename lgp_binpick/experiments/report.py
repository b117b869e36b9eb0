"""Reporting: an experiment's plots and ``table.md``, and the results page generated from the committed
result files (``lgp-binpick report``: ``docs/results.md`` and the README's results block).

Every ``DIR/*/results.json`` written by ``lgp-binpick experiment NAME ... --out DIR/NAME`` becomes rows of
one table (ours beside the paper's, the run's size beside each), with the deviations from the paper
explained (:func:`page`, :func:`readme_block`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.experiments.registry import PAPER
from lgp_binpick.experiments.stats import picks_curve, summarise_arm

# ------------------------------------------------------------------------------------------ one experiment's outputs


def plot_experiment(name: str, by_key: dict[str, list[dict]], out: Path) -> list[str]:
    """The plots of experiment ``name`` under ``out`` (``picks.png``: mean successful picks over grasp
    rounds with 95 % bands; ``robot_usage.png``: rounds with one and with more robots; ``cycle_ms.png`` for
    ``four-arm``: the planning times beside the paper's mean); returns the files' names.

    Args:
        name: the experiment.
        by_key: its episode records by arm (:func:`~lgp_binpick.experiments.stats.by_key`).
        out: the output folder.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []

    def save(fig, filename: str) -> None:
        fig.tight_layout()
        fig.savefig(out / filename, dpi=120)
        plt.close(fig)
        files.append(filename)

    if name in ("centred", "excentred", "policies", "robot-usage"):
        fig, ax = plt.subplots(figsize=(5, 3.6))
        R = max((e["rounds"] for eps in by_key.values() for e in eps), default=1)
        for key, eps in by_key.items():
            c = picks_curve(eps, R)
            m = c.mean(0)
            h = 1.96 * c.std(0, ddof=1) / np.sqrt(len(c)) if len(c) > 1 else np.zeros_like(m)
            x = np.arange(R + 1)
            ax.plot(x, m, label=key)
            ax.fill_between(x, m - h, m + h, alpha=0.25)
        ax.set_xlabel("grasp round")
        ax.set_ylabel("successful picks (mean, 95% CI)")
        ax.set_title(f"{name}")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        save(fig, "picks.png")
    if name in ("robot-usage", "centred", "excentred", "policies"):
        fig, ax = plt.subplots(figsize=(5, 3.2))
        keys = list(by_key)
        one = [summarise_arm(by_key[k], 1)["robot_usage"].get("1", 0.0) * 100 for k in keys]
        ax.bar(np.arange(len(keys)), one, label="one robot")
        ax.bar(np.arange(len(keys)), [100 - v for v in one], bottom=one, label="two or more robots")
        ax.set_xticks(np.arange(len(keys)), keys, rotation=20, fontsize=7)
        ax.set_ylabel("share of rounds [%]")
        ax.legend(fontsize=8)
        save(fig, "robot_usage.png")
    if name == "four-arm":
        fig, ax = plt.subplots(figsize=(4.5, 3.2))
        for key, eps in by_key.items():
            cyc = [r["cycle_ms"] for e in eps for r in e["rounds_detail"]]
            ax.hist(cyc, bins=20, alpha=0.6, label=key)
        ax.axvline(605.0, color="r", ls="--", label="paper mean 605 ms")
        ax.set_xlabel("task + motion planning [ms]")
        ax.legend(fontsize=8)
        save(fig, "cycle_ms.png")
    return files


def _gain(s: dict, key: str, with_ci: bool) -> str:
    """``+12.3 % [+5, +20]``: the relative gain ``s[key]`` and its interval ``s[key + '_ci95']``; ``-`` if absent."""
    if key not in s:
        return "-"
    out = f"{s[key] * 100:+.1f} %"
    ci = s.get(f"{key}_ci95")
    if with_ci and ci and all(v == v for v in ci):
        out += f" [{ci[0] * 100:+.0f}, {ci[1] * 100:+.0f}]"
    return out


def _share(v) -> str:
    return "-" if v is None or v != v else f"{v * 100:.0f} %"


def experiment_table(name: str, results: dict, meta: dict) -> str:
    """The ``table.md`` of experiment ``name``: every arm's row beside the paper's number (Markdown).

    Args:
        name: the experiment.
        results: its results.json content (``policies``: each arm's summary).
        meta: its settings (bins, trials, objects, grasps, planner, executor).
    """
    pol = results["policies"]
    lines = [f"# experiment `{name}`", "",
             f"{meta['bins']} bins x {meta['trials']} trials, {meta['n_objects'] or 'default'} objects per bin, "
             f"grasps {meta['grasps']}, planner {meta['planner']}, executor {meta['executor']}.", ""]
    if name in ("centred", "excentred", "policies", "robot-usage"):
        ref = "split_space" if name == "excentred" and "sequential" not in pol else "sequential"
        lines += ["Grasp rounds are counted until the episode ends (bin empty, or no grasp left for "
                  "`max_idle_rounds` rounds); `picked` says how much of the bins that cleared.", "",
                  f"Brackets: 95 % bootstrap interval over bins (paired with the {ref} run).", "",
                  f"| policy | picked / objects | grasp rounds (per trial, all bins) | picks / round | vs {ref} | picks / min of execution | vs {ref} | success rate | 1 robot | 2 robots | collisions | cycle ms (median, wall) | paper |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for k, s in pol.items():
            u = s["robot_usage"]
            against = s.get(f"vs_{ref}_key", ref)  # the arm this one was compared with
            vs, vs_t = (_gain(s, f"{what}_vs_{ref}", k != against) for what in ("picking_rate", "throughput"))
            if against not in (ref, k):  # compared with a variant of the reference
                vs += f" (vs {against})"
            paper = ""
            if name == "policies" and k in PAPER["policies"]:
                paper = f"{PAPER['policies'][k]} rounds / 100 objects"
            if name == "robot-usage" and k in PAPER["robot-usage"]:
                paper = "1 robot {:.1f} %, 2 robots {:.1f} %".format(*PAPER["robot-usage"][k])
            if name in ("centred", "excentred") and k != "sequential":
                paper = PAPER[name] if k == "kinematic" else ""
            lines.append(f"| {k} | {s['picked']} / {s['objects']} | {s['rounds_to_clear']:.1f} | {s['picks_per_round']:.2f} | {vs} | "
                         f"{s.get('picks_per_exec_min', float('nan')):.2f} | {vs_t} | {s['success_rate'] * 100:.1f} % | "
                         f"{u.get('1', 0) * 100:.1f} % | {sum(v for kk, v in u.items() if kk != '1') * 100:.1f} % | {s['collisions']} | "
                         f"{s['cycle_ms_median']:.1f} | {paper} |")
        reasons = ("no_top_grasp", "covered", "failed", "unreachable", "missed")
        lines += ["", "Where the objects that were not picked went: failed grasps by what the simulator saw, objects "
                  "outside bin and zones, objects left in the bin by reason (`left_reasons`).", "",
                  "| policy | grasps | failed: not lifted | failed: lost after the lift | of those, left the fingers in | knocked out | "
                  + " | ".join(f"left: {r}" for r in reasons) + " | in a drop zone | bins picked clear | bins emptied | bins all in the zones |",
                  "|---" * (10 + len(reasons)) + "|"]
        for k, s in pol.items():
            f = s.get("failed_picks", {})
            where = ", ".join(f"{ph} {n}" for ph, n in f.get("lost_in_phase", {}).items()) or "-"
            lines.append(f"| {k} | {s.get('grasp_attempts', '-')} | {f.get('not_lifted', '-')} | {f.get('lost_after_lift', '-')} | "
                         f"{where} | {s.get('knocked_out', '-')} | " + " | ".join(str(s["left_in_bin"].get(r, "-")) for r in reasons)
                         + f" | {s.get('in_zones', '-')} | {_share(s.get('bins_cleared'))} | {_share(s.get('bins_emptied'))} | "
                         f"{_share(s.get('bins_to_zones'))} |")
        diag = {k: s["failed_picks"] for k, s in pol.items() if "diagnosed" in s.get("failed_picks", {})}
        if diag:
            lines += ["", "The grasps that never lifted their object, by what lay between both fingers once the gripper "
                      "closed (`failed_picks.not_lifted_as`), and all failed grasps by their aim and descent.", "",
                      "| policy | not lifted | closed on nothing | on several objects | on another than aimed at | "
                      "slipped off the one aimed at | failed grasps aimed at no object | failed grasps whose open "
                      "fingers touched an object |", "|---" * 8 + "|"]
            for k, f in diag.items():
                a = f["not_lifted_as"]
                lines.append(f"| {k} | {f['not_lifted']} | {a['closed_empty']} | {a['closed_several']} | {a['closed_other']} | "
                             f"{a['slipped']} | {f['aimed_at_no_object']} / {f['diagnosed']} | {f['touched_before_closing']} / {f['diagnosed']} |")
    if name == "four-arm":
        p = PAPER["four-arm"]
        keys = list(pol)
        lines += ["| four arms, one round | " + " | ".join(keys) + " | paper |", "|---" * (len(keys) + 2) + "|"]
        pct = lambda v: "—" if v != v else f"{v * 100:.1f} %"  # noqa: E731  (nan: no such round)
        rows = [("rounds in which all four arms act", lambda s: pct(s["all_arms_share"]), "100 % (all)"),
                ("grasp success in those rounds (the paper's measure)", lambda s: pct(s["all_arms_success_rate"]), f"{p['success_rate'] * 100:.1f} %"),
                ("its 95 % interval (bootstrap over bins)", lambda s: " – ".join(pct(v) for v in s.get("all_arms_success_ci95", (np.nan, np.nan))), ""),
                ("of those rounds, staggered (two waves)", lambda s: pct(s["staggered_share"]), "0 % (simultaneous)"),
                ("share of the 4 objects picked in the round", lambda s: pct(s["one_round_pick_share"]), ""),
                ("grasp success of the arms used (all rounds)", lambda s: pct(s["robot_success_rate"]), ""),
                ("rounds using 2 / 3 / 4 arms", lambda s: " / ".join(f"{s['arm_usage'].get(str(k), 0) * 100:.0f}" for k in (2, 3, 4)) + " %", "0 / 0 / 100 %"),
                ("arms used (mean)", lambda s: f"{s['arms_used_mean']:.2f}", "4"),
                ("task planning [ms] mean / median", lambda s: f"{s['task_ms_mean']:.1f} / {s['task_ms_median']:.1f}", f"{p['task_ms']} (mean)"),
                ("motion planning [ms] mean / median", lambda s: f"{s['motion_ms_mean']:.1f} / {s['motion_ms_median']:.1f}", f"{p['motion_ms']} (mean)"),
                ("task + motion [ms] mean / median", lambda s: f"{s['cycle_ms_mean']:.1f} / {s['cycle_ms_median']:.1f}", f"{p['cycle_ms']} (mean)"),
                ("task + motion, CPU time [ms] median", lambda s: f"{s['cycle_cpu_ms_median']:.1f}", "")]
        for label, f, paper in rows:
            lines.append(f"| {label} | " + " | ".join(f(pol[k]) for k in keys) + f" | {paper} |")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------ the results page

#: the folder of result files
RESULTS_DIR = Path("docs/results")
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
COMMAND = "lgp-binpick report --write docs/results.md --readme README.md"
#: the order of the experiments in the table (others follow by name)
ORDER = ("centred", "excentred", "policies", "four-arm", "robot-usage")
#: the paper's size of every experiment: bins x trials (Sec. V-A)
PAPER_SIZE = (10, 10)
#: the motion planner of the experiments' reference runs (``docs/results/<experiment>``): the baseline
#: ``sampling``, the loop's default when they were run (``MotionConfig.planner`` is ``round`` since); a run folder
#: with another gets its own rows, labelled with its planner
DEFAULT_PLANNER = "sampling"


def _experiment(data: dict) -> str:
    return data["meta"]["experiment"]


def _planner(data: dict) -> str:
    return data["meta"].get("planner") or DEFAULT_PLANNER


def load_results(folder: Path = RESULTS_DIR) -> dict[str, dict]:
    """Run folder name -> the content of its ``results.json``, for every ``folder/*/results.json``, in the
    experiments' order (:data:`ORDER`), a run with the default planner before one with another
    (``centred``, then ``centred-round`` from ``--planner round``).

    Raises:
        InvalidInputError: a file that is not an experiment's results (no ``meta.experiment``).
    """
    out = {}
    for path in sorted(Path(folder).glob("*/results.json")):
        data = json.loads(path.read_text())
        name = data.get("meta", {}).get("experiment")
        if not name or "policies" not in data:
            raise InvalidInputError(f"{path} is not the results.json of `lgp-binpick experiment`")
        out[path.parent.name] = data

    def order(kv):
        name = _experiment(kv[1])
        return (ORDER.index(name) if name in ORDER else len(ORDER), name, _planner(kv[1]) != DEFAULT_PLANNER, kv[0])
    return dict(sorted(out.items(), key=order))


def _pct(v: float | None, signed: bool = False) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    return f"{v * 100:+.1f} %" if signed else f"{v * 100:.1f} %"


def _ci(ci: Sequence[float] | None, signed: bool = False) -> str:
    if not ci or any(c is None or (isinstance(c, float) and math.isnan(c)) for c in ci):
        return ""
    lo, hi = ci
    return f" [{lo * 100:+.0f}, {hi * 100:+.0f}]" if signed else f" [{lo * 100:.1f}, {hi * 100:.1f}]"


def size(data: dict) -> str:
    """The run's size as the table states it: ``bins × trials`` (the paper's, :data:`PAPER_SIZE`, heads its column)."""
    m = data["meta"]
    return f"{int(m['bins'])} × {int(m['trials'])}"


def rows(name: str, data: dict) -> list[tuple[str, str, str]]:
    """The table rows of one experiment.

    Args:
        name: the experiment (``centred``, ``excentred``, ``policies``, ``four-arm``, ``robot-usage``).
        data: its ``results.json``.

    Returns:
        (measure, ours, paper) per row; none for an experiment the paper has no number for.
    """
    pol, out = data["policies"], []
    if name == "centred":
        for k in ("kinematic", "split_space"):
            if k in pol and "picking_rate_vs_sequential" in pol[k]:
                s = pol[k]
                out.append((f"two arms, centred: picks per grasp round over sequential ({k})",
                            _pct(s["picking_rate_vs_sequential"], True) + _ci(s.get("picking_rate_vs_sequential_ci95"), True),
                            "≈ +28 %"))
        s = pol.get("kinematic", {})
        if isinstance(s.get("picks_per_exec_min"), (int, float)) and s["picks_per_exec_min"] == s["picks_per_exec_min"]:
            lo, hi = s.get("picks_per_exec_min_ci95") or (math.nan, math.nan)
            out.append(("two arms, centred: picks per minute of execution (kinematic)",
                        f"{s['picks_per_exec_min']:.1f}" + (f" [{lo:.1f}, {hi:.1f}]" if lo == lo and hi == hi else ""),
                        "—"))
    elif name == "excentred":
        s = pol.get("kinematic", {})
        if "picking_rate_vs_split_space" in s:
            out.append(("two arms, excentred: kinematic feasibility over split space (picks per round)",
                        _pct(s["picking_rate_vs_split_space"], True) + _ci(s.get("picking_rate_vs_split_space_ci95"), True),
                        "≈ +31 %"))
    elif name == "policies":
        bins = int(data["meta"]["bins"])
        for k, s in pol.items():
            if k in PAPER["policies"]:
                per10 = s["rounds_to_clear_per_bin"] * 10
                out.append((f"grasp rounds per 10 bins of 10 objects ({k})",
                            f"{per10:.1f} ({s['picked']} of {s['objects']} picked"
                            + (f"; {bins} bins scaled to 10)" if bins != 10 else ")"),
                            f"{PAPER['policies'][k]}"))
    elif name == "four-arm":
        p = PAPER["four-arm"]
        for k in ("kinematic", "kinematic/stagger"):  # the paper's setting (simultaneous), then ours (two waves)
            s = pol.get(k)
            if s is None:
                continue
            out.append((f"four arms, one round: grasp success when all four act ({k})",
                        _pct(s.get("all_arms_success_rate")) + _ci(s.get("all_arms_success_ci95")),
                        _pct(p["success_rate"])))
            out.append((f"four arms: rounds in which all four act ({k})", _pct(s.get("all_arms_share")), "100 %"))
            out.append((f"four arms: task + motion planning per round, mean [ms] ({k})",
                        f"{s['task_ms_mean']:.1f} + {s['motion_ms_mean']:.1f} = {s['cycle_ms_mean']:.1f}",
                        f"{p['task_ms']} + {p['motion_ms']} = {p['cycle_ms']}"))
    elif name == "robot-usage":
        for k, (one, two) in PAPER["robot-usage"].items():
            if k in pol:
                u = pol[k]["robot_usage"]
                out.append((f"rounds with 1 / 2 robots ({k})",
                            f"{u.get('1', 0.0) * 100:.1f} / {sum(v for kk, v in u.items() if kk != '1') * 100:.1f} %",
                            f"{one:.1f} / {two:.1f} %"))
    return out


def planners(results: dict[str, dict]) -> list[str]:
    """The planners of the runs, :data:`DEFAULT_PLANNER` first, the others by name: the table's columns."""
    found = {_planner(d) for d in results.values()}
    return sorted(found, key=lambda p: (p != DEFAULT_PLANNER, p))


def results_table(results: dict[str, dict]) -> str:
    """The results table (Markdown): one row per measure, one column per planner (:func:`planners`), then the
    paper's number at the paper's size.

    Each cell carries its own run's size (bins × trials): two planners' runs of one experiment may differ in
    size, and then they share only their first bins (problem seeds ``0 .. B-1``), so the cells of one row are
    two estimates beside each other, not a paired comparison. Two runs of one experiment with one planner
    (two folders) give separate rows, each measure named with its folder.
    """
    cols = planners(results)
    table: dict[str, dict] = {}  # measure -> {"paper": ..., planner: cell}
    seen: dict[tuple[str, str], str] = {}  # (experiment, planner) -> the first run folder
    for run, data in results.items():
        name, planner = _experiment(data), _planner(data)
        first = seen.setdefault((name, planner), run)
        for measure, ours, paper in rows(name, data):
            if first != run:
                measure = f"{measure} [`{run}`]"
            row = table.setdefault(measure, {"paper": paper})
            row[planner] = f"{ours} at {size(data)}"
    pb, pt = PAPER_SIZE
    lines = ["| measure | " + " | ".join(f"`{c}`" for c in cols) + f" | paper ({pb} × {pt}) |",
             "|---" * (len(cols) + 2) + "|"]
    for measure, row in table.items():
        lines.append(f"| {measure} | " + " | ".join(row.get(c, "not run") for c in cols) + f" | {row['paper']} |")
    if not table:
        lines = ["| measure | ours | paper |", "|---|---|---|", "| (no result files) | | |"]
    return "\n".join(lines) + "\n"


def _settings(data: dict) -> str:
    m = data["meta"]
    ex = ", ".join(m["executor"]) if isinstance(m.get("executor"), list) else m.get("executor")
    objects = m.get("n_objects") or "the problem's own number of"
    return (f"{m['bins']} bins × {m['trials']} trial{'s' if int(m['trials']) != 1 else ''}, {objects} objects per bin, grasps `{m['grasps']}`, planner "
            f"`{m['planner']}`, executor `{ex}`, policies {', '.join(f'`{p}`' for p in m['policies'])}")


def _command(data: dict, folder: str | None = None) -> str:
    m = data["meta"]
    parts = [f"lgp-binpick experiment {m['experiment']} --bins {m['bins']} --trials {m['trials']}"]
    if m.get("n_objects"):
        parts.append(f"--n-objects {m['n_objects']}")
    ex = m["executor"][0] if isinstance(m.get("executor"), list) and len(m["executor"]) == 1 else "auto"
    parts.append(f"--executor {ex} --grasps {m['grasps']} --planner {m['planner']}")
    if m.get("tilt_grasps"):
        parts.append("--tilt-grasps")
    parts += [f"--preset {p}" for p in m.get("presets", ())]
    parts += [f"--set {k}={v}" for k, v in m.get("set", {}).items()]
    parts.append(f"--out docs/results/{folder or m['experiment']}")
    return " ".join(parts)


#: why each experiment's numbers differ from the paper's (printed under the run, whatever its size)
EXPLAIN = {
    "centred": (
        "The paper reports about +28 % for both two-arm policies. Ours is larger: at 10 × 10 with the code "
        "that closed issue 7, +58.1 % [+49.8, +67.1] for kinematic feasibility and +54.3 % [+46, +64] for "
        "split space (`s21-centred-default` in [loop.md](loop.md)). The paper's own Table II has two robots acting in 63–66 % of its centred rounds, "
        "which with equal grasp success would give +63–66 % picks per round; its +28 % must therefore count "
        "failed two-arm grasps or measure the rate differently (its Fig. 2 plots successful picks over rounds), "
        "which the paper does not say. Our sequential baseline is the same loop with one arm per round."),
    "excentred": (
        "The paper reports kinematic feasibility about +31 % over split space on excentred bins. Ours is smaller "
        "at 10 × 2: +22.1 % [+13, +31] (with earlier code +4.1 % [−6, +16], [loop.md](loop.md), "
        "`s10-excentred`). Kinematic feasibility uses two robots in 68.9 % of the rounds against split space's "
        "45.0 % (the paper: 61.4 % and 40.6 %), and its grasps succeed as often or more (91.3 % against 87.0 %)."),
    "policies": (
        "The paper counts the grasp rounds to pick all 100 objects of 10 bins (86, 88 and 88). Ours end an "
        "episode when no grasp is left, with some objects still in the bin (the picked count beside the "
        "rounds), so fewer rounds here do not mean a faster clearance; the row scales the run's bins to 10. "
        "Here all seven policies took 60–64 rounds and picked 91–98 of the 100 objects (with earlier code, "
        "60–69 rounds and 86–92 objects: [loop.md](loop.md))."),
    "four-arm": (
        "The paper's four arms grasp simultaneously in one round and succeed in 89.5 %. Ours, with the "
        "descend and lift in the joint feasibility test, never find four simultaneous grasps over the bin "
        "(`kinematic`: all four act in 0 % of the rounds); staggered rounds (`/stagger`: two waves) let all "
        "four act. The best measured variant reached 97.1 % [93.3, 100] at 10 × 10 ([loop.md](loop.md), "
        "`s21-four-arm`). Planning times are wall-clock on the machine that ran the file: the paper's 605 ms "
        "is its mean, 90 % of it task planning."),
    "robot-usage": (
        "Table II of the paper: the share of rounds with one and with two robots. Ours count the executed "
        "rounds; a round whose two-arm actions could not be planned falls back to one arm (the paper's "
        "fallback to sequential picking). The paper's excentred gap between the policies (two robots in "
        "40.6 % and 61.4 % of the rounds) appears in ours as 40.5 % and 68.3 % (with earlier code at 10 × 2, "
        "43.2 % and 57.4 %: [loop.md](loop.md), `s10-excentred`)."),
}

#: what a run with another planner than :data:`DEFAULT_PLANNER` is (printed under it)
PLANNER_NOTE = {
    "round": (
        "The same experiment with the round optimiser (`--planner round`: the sampling plan first, then the "
        "whole round of all active arms as one time-optimal NLP, the sampling plan its fallback; "
        "[motion.md](motion.md), [loop.md](loop.md) \"The round optimiser in the loop\"; the loop's default "
        "since issue 30). Its numbers are the table's `round` column; the execution rate, which the optimiser "
        "is for, is the full table's \"picks / min of execution\"."),
}


#: what a run with another planner shows, by (experiment, planner) (printed under it, after :data:`PLANNER_NOTE`)
EXPLAIN_PLANNER = {
    ("centred", "round"): (
        "Paired with the sampling run of the same bins and trials at the same code (totals per bin of the two "
        "runs' `episodes.json`, 95 % bootstrap over the 10 bins, computed outside `experiment`, which pairs "
        "policies, not planners): the round planner picks 2.90× [2.72, 3.09] as many objects per minute of "
        "execution with kinematic feasibility, 2.76× [2.53, 3.00] with split space and 3.00× [2.88, 3.15] "
        "with one arm, and the same per round (+2.7 % [−2.7, +8.3], −3.4 % [−10.5, +4.6], +4.1 % [−0.3, "
        "+9.7]). Every one of its 451 rounds executed the optimised plan (no fallback), with no contact."),
    ("excentred", "round"): (
        "Paired with the sampling run of the same bins, trials and code (as in `centred-round`): the round "
        "planner picks 3.06× [2.88, 3.26] (split space) and 2.81× [2.66, 2.98] (kinematic feasibility) as "
        "many objects per minute of execution. Per round kinematic feasibility picks the same (−1.9 % [−7.7, "
        "+5.2]) but split space 8.8 % [+1.5, +16.2] more (two arms in 53 % of its rounds against 45 %), so "
        "the gap between them shrinks to +10.2 % [+0, +22] from the sampling run's +22.1 % [+13, +31] (the "
        "paper: +31 %). No two-arm motion failed with either planner; split space found no joint action in 64 "
        "of 137 rounds against 82 of 149, a difference in the bins each run leaves behind, not in planning. "
        "Every one of the 258 rounds executed the optimised plan, with no contact."),
    ("policies", "round"): (
        "Paired with the sampling run of the same bins and code (as in `centred-round`): the three policies "
        "the paper counts pick 2.75–2.80× as many objects per minute of execution (kinematic 2.80× [2.55, "
        "3.05]) and the same per round (+0.5 %, +2.2 %, −1.0 %, intervals of about ±8 %): 65, 60 and 62 rounds "
        "against 64, 62 and 64, picking 98, 94 and 94 against 96, 95 and 98. Every one of the 434 rounds "
        "executed the optimised plan, with no contact."),
    ("robot-usage", "round"): (
        "Paired with the sampling run of the same bins, trials and code (as in `centred-round`): 2.80–3.20× as "
        "many picks per minute of execution in each arm; per round no difference in three arms (+1.1 %, "
        "+0.5 %, −1.1 %, intervals of ±8–12 %), but excentred split space +14.9 % [+6.9, +26.2], with two arms in 52.9 % of its rounds against 40.5 % (the paper: "
        "40.6 %), as in `excentred-round`. Every one of the 258 rounds executed the optimised plan, with no "
        "contact."),
    ("four-arm", "round"): (
        "The round planner's carrier limit (`RoundStageConfig.sampled_carriers`, 1: a joint action whose "
        "linear plan samples a transfer with more than one arm carrying is not planned, and the loop tries the "
        "next, then one arm) refuses most three- and four-arm actions here, whose transfers mostly need "
        "sampling: `kinematic` uses 1.2 arms on average, and all four act in 30 % of the `kinematic/stagger` "
        "rounds, against 2.9 arms and 70 % in the sampling run of the same bins at the same code. The same 10 "
        "bins with the limit out of the way (`--policies kinematic,kinematic/stagger --set "
        "motion.sampled_carriers=4`): 2.9 arms, all four in 70 % of the staggered rounds with 85.7 % [70.8, "
        "100] of their grasps succeeding (sampling: 89.3 % [80.0, 100]), 29 and 33 of the 40 objects picked "
        "against 12 and 21, 0 contacts either way. The limit is for the transit losses of whole bins on the "
        "three-arm cell ([cells.md](cells.md)), which one round does not show. 79 of the 80 rounds executed "
        "the optimised plan (one `collision` fallback: the dense check refused it). The round planner's "
        "motion times include the refused actions' sampled transfers and were measured at a load of 5–7 "
        "on 2 cores, the sampling run's at a lower one."),
}


def _exec_rate(data: dict) -> str:
    """``kinematic 20.7, sequential 11.0``: each arm's picks per minute of execution, where recorded."""
    return ", ".join(f"`{k}` {s['picks_per_exec_min']:.1f}" for k, s in data["policies"].items()
                     if isinstance(s.get("picks_per_exec_min"), (int, float)) and s["picks_per_exec_min"] == s["picks_per_exec_min"])


DEVIATIONS = """\
## How ours differs from the paper's, and why

- **Size.** The paper runs every experiment on 10 bins × 10 trials. Each cell gives its run's size;
  a small run's interval is wide (over 10 × 10 the 95 % interval of a picking rate is about ±8 % of it,
  ±11–18 % with one trial per bin: [limitations.md](limitations.md)); no row here is at full size.
- **Code.** Both columns' runs were made on one code version (`fbb0095`: the round planner with issue 30's
  changes, the full-limit transfer, the closing check on by default, the staggered rounds in the NLP, the
  carrier limit), the same bins and trials per experiment; `four-arm`'s sampling bins 0–4 repeat the fingerprints
  of the earlier run at `6e652fc`. The smaller runs before (5 × 2 and less) are in the git history.
- **Simulator and objects.** The paper uses PyBullet and the YCB meshes; we use MuJoCo and, by default,
  primitive stand-ins of the same five objects with their published masses and extents
  ([foundation.md](foundation.md)). Real meshes load with `--objects DIR`; one grasp in three fails on
  them, against one in five on the stand-ins ([limitations.md](limitations.md)).
- **The bin.** The paper's objects lie "on a flat surface"; the default cell `panda_dual` has a walled bin
  (0.36 × 0.44 m, 4 cm walls) and 5 cm trays around the drop zones. Objects by a wall get no top-down grasp,
  so fewer bins empty than on the flat surface (`--cell panda_dual_table`), where every bin empties
  ([loop.md](loop.md), "On the paper's flat surface").
- **Grasps.** Ours come from a depth-only GR-ConvNet trained on our synthetic bins (`--grasps detector`),
  the paper's from its grasp network on RGB-D; the authors' Cornell weights find no labelled grasp on our
  synthetic images ([perception.md](perception.md)).
- **Motion planner.** The paper plans with BIT* and executes the sampled motion. Both our columns first
  plan the round by sampling: the straight joint motion, which is free in most two-arm rounds, then
  RRT-Connect where it collides (BIT* reached 78 % within 1 s on four arms after tuning:
  [motion.md](motion.md)). `sampling`, the baseline, executes that plan. `round`, the default, optimises the
  whole round of all active arms as one time-optimal CasADi NLP from it (through the via-points at speed, to
  park poses), executes it at the NLP's own timing (TOPPRA retimes only the sampled segments it keeps) after
  a dense check on the exact meshes, with the sampled plan as its counted fallback
  ([loop.md](loop.md), "The round optimiser drives the loop"). It is for execution time (the full tables'
  "picks / min of execution"); the picking measures differ between the columns through what MuJoCo makes
  of each motion (grasps, drops), after which the episodes part.
- **What a number means.** "Picks per grasp round over sequential" is our reading of the paper's
  "picking rate": successful picks per round (both arms' picks counted in one round), relative to one arm
  picking alone, with a 95 % bootstrap interval over bins paired with the sequential run of the same bins.
  Grasp rounds "to clear" count rounds until the episode ends (bin empty, or no grasp left); the picked
  count beside them says how much of the bins that cleared.
- **Timings.** Planning times are wall-clock measurements on whatever machine ran the files: they vary
  with its load and do not reproduce (the records' decisions do: "Reproducibility" in the README). The
  paper's are its means on its machine.
"""


def page(results: dict[str, dict], folder: Path = RESULTS_DIR) -> str:
    """The whole ``docs/results.md``: the table, each run's settings and command, the deviations.

    Args:
        results: from :func:`load_results`.
        folder: where they were read (a run's ``table.md`` there, when present, is linked).
    """
    lines = ["# Results", "", "*Generated by `" + COMMAND + "` from `docs/results/*/results.json`: do not edit by hand.*",
             "", "Ours beside the paper's (IMAPIP, Sec. V, Tables I and II), one column per motion planner "
             f"(`{DEFAULT_PLANNER}`, the baseline; `round`, the default). Each cell ends with its run's size: bins "
             "(problem seeds `0 .. B-1`) × trials (policy seeds per bin, `episode_seed`). Where a row's two sizes "
             "differ, its cells are two estimates side by side, not a paired comparison.", "", results_table(results).rstrip("\n"),
             "", "## The runs", "",
             "Each run below states its size and its command. At the paper's size, into the same folders, then "
             "this page again:", "", "```",
             *(f"lgp-binpick experiment {n} --bins 10 --trials 10 --executor mujoco --grasps detector "
               f"--planner {DEFAULT_PLANNER} --out docs/results/{n}" for n in ORDER),
             *(f"lgp-binpick experiment {_experiment(d)} --bins 10 --trials 10 --executor mujoco --grasps detector "
               f"--planner {_planner(d)} --out docs/results/{run}" for run, d in results.items() if _planner(d) != DEFAULT_PLANNER),
             COMMAND, "```", ""]
    for run, data in results.items():
        name, planner = _experiment(data), _planner(data)
        lines += [f"### `{run}`", "", _settings(data) + ".", "", "```", _command(data, run), "```", ""]
        if planner == DEFAULT_PLANNER and name in EXPLAIN:
            lines += [EXPLAIN[name], ""]
        if planner != DEFAULT_PLANNER:
            note = PLANNER_NOTE.get(planner, f"The same experiment with the `{planner}` planner.")
            base = {r: d for r, d in results.items() if _experiment(d) == name and _planner(d) == DEFAULT_PLANNER}
            for r, d in base.items():
                note += (f" `{r}`, the `{DEFAULT_PLANNER}` planner's run, has the same size (the same bins and trials): "
                         "the two are paired." if size(d) == size(data) else
                         f" `{r}`, the `{DEFAULT_PLANNER}` planner's run, is {size(d)} against this run's {size(data)}: "
                         f"they share the first {min(int(d['meta']['bins']), int(data['meta']['bins']))} bins only, "
                         "so the two are estimates side by side, not a paired comparison.")
            rates = {r: (_exec_rate(d), size(d)) for r, d in {**base, run: data}.items()}
            if rates[run][0]:
                note += " Picks per minute of execution: " + "; ".join(f"in `{r}` ({n}) {v}" for r, (v, n) in rates.items() if v) + "."
            lines += [note, ""]
            if (name, planner) in EXPLAIN_PLANNER:
                lines += [EXPLAIN_PLANNER[name, planner], ""]
        if (Path(folder) / run / "table.md").exists():
            lines += [f"Its full table (every policy, where the objects not picked went): [results/{run}/table.md]"
                      f"(results/{run}/table.md); one fingerprint per episode: `results/{run}/fingerprints.txt`.", ""]
    return "\n".join(lines) + "\n" + DEVIATIONS


def readme_block(results: dict[str, dict]) -> str:
    """The README's results section body: the table and the command that regenerates it."""
    return (f"{BEGIN}\n{results_table(results)}\nGenerated by `{COMMAND}` from the result files in `docs/results/` "
            f"(the experiments' commands and every deviation from the paper: [docs/results.md](docs/results.md)).\n{END}")


def replace_block(text: str, block: str) -> str:
    """``text`` with the part between the markers (markers included) replaced by ``block``.

    Raises:
        InvalidInputError: the markers are missing or out of order.
    """
    i, j = text.find(BEGIN), text.find(END)
    if i < 0 or j < i:
        raise InvalidInputError(f"no {BEGIN} ... {END} block to replace")
    return text[:i] + block + text[j + len(END):]
