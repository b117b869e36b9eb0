"""``lgp-binpick import-objects``: build a mesh object folder from the official YCB download.

Input: the YCB layout ``<id>_<name>/google_16k/textured.obj`` (e.g. ``011_banana/google_16k/textured.obj``).
Output: the layout :func:`lgp_binpick.objects.load_object_set` reads (``--objects DIR`` of every command)::

    <name>/visual.obj          the surface (largest connected component, texture dropped), metres,
                               origin at the centre of mass (uniform density), source axes
    <name>/collision_XX.stl    convex pieces (CoACD decomposition, each re-hulled)
    objects.json               mass, volume, extents, COM offset, inertia, piece counts

``<name>`` is the YCB name without its number (``011_banana`` -> ``banana``). Masses are the published YCB
masses for the objects whose published mass the library knows (:data:`lgp_binpick.objects.YCB_FACTS`),
otherwise ``--density`` times the volume. The decomposition needs the optional ``mesh`` extra
(``pip install 'lgp-binpick[mesh]'``, which installs ``coacd``). The YCB meshes are CC BY 4.0: credit the
YCB authors (Calli et al. 2015) when you publish results made with them.
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import sys
from pathlib import Path

import numpy as np

from lgp_binpick.commands.common import print_json
from lgp_binpick.errors import InvalidInputError, LgpError, UnknownNameError

log = logging.getLogger(__name__)

_YCB_DIR = re.compile(r"^(\d{3})_(.+)$")


def register(subparsers) -> None:
    p = subparsers.add_parser("import-objects", help="build a mesh object folder (--objects DIR) from the YCB download")
    p.add_argument("--ycb", required=True, metavar="DIR", help="YCB folder holding <id>_<name>/google_16k/textured.obj")
    p.add_argument("--out", required=True, metavar="DIR", help="output object folder")
    p.add_argument("--names", nargs="+", default=None, help="objects to import (011_banana or banana); default: all")
    p.add_argument("--threshold", type=float, default=0.03, help="CoACD concavity threshold (default: 0.03)")
    p.add_argument("--max-hulls", type=int, default=16, help="at most this many convex pieces per object (default: 16)")
    p.add_argument("--max-hull-vertices", type=int, default=64, help="at most this many vertices per piece (default: 64)")
    p.add_argument("--density", type=float, default=1000.0, help="[kg/m^3] for objects without a published mass")
    p.add_argument("--fast", action="store_true", help="coarse, quick decomposition (for tests and previews)")
    p.add_argument("--seed", type=int, default=0, help="CoACD seed")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def _require_coacd():
    try:
        import coacd
    except ImportError as exc:
        raise LgpError(
            "import-objects needs the convex decomposition package 'coacd', which is not installed; "
            "install the optional 'mesh' extra: pip install 'lgp-binpick[mesh]' (or pip install coacd)"
        ) from exc
    return coacd


def find_ycb_objects(ycb_dir: str | Path) -> dict[str, Path]:
    """YCB object folders under ``ycb_dir`` that hold ``google_16k/textured.obj``, keyed ``<id>_<name>``."""
    root = Path(ycb_dir)
    if not root.is_dir():
        raise InvalidInputError(f"YCB folder {root} does not exist")
    out = {}
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        if _YCB_DIR.match(d.name) and (d / "google_16k" / "textured.obj").is_file():
            out[d.name] = d / "google_16k" / "textured.obj"
    if not out:
        raise InvalidInputError(f"{root} holds no YCB objects (expected <id>_<name>/google_16k/textured.obj, e.g. 011_banana)")
    return out


def _clean_surface(path: Path):
    """The largest connected component of the OBJ's surface, duplicate vertices merged, texture dropped."""
    import trimesh

    raw = trimesh.load(path, force="mesh", process=False)
    m = trimesh.Trimesh(np.asarray(raw.vertices, float), np.asarray(raw.faces), process=True)
    m.merge_vertices(merge_tex=True, merge_norm=True)
    parts = m.split(only_watertight=False)
    if len(parts) > 1:
        m = max(parts, key=lambda p: len(p.faces))
    if not m.is_winding_consistent:
        trimesh.repair.fix_winding(m)
    if m.is_watertight and m.volume < 0:
        m.invert()
    return m


def import_object(
    textured_obj: str | Path,
    out_dir: str | Path,
    name: str,
    mass: float | None = None,
    density: float = 1000.0,
    threshold: float = 0.03,
    max_hulls: int = 16,
    max_hull_vertices: int = 64,
    fast: bool = False,
    seed: int = 0,
) -> dict:
    """Import one YCB mesh into ``out_dir/name`` and return its ``objects.json`` entry.

    Args:
        textured_obj: the YCB ``google_16k/textured.obj``.
        out_dir: the object folder (``out_dir/name`` is created).
        name: object name.
        mass: [kg]; None: ``density`` [kg/m^3] times the volume.
        threshold: CoACD concavity threshold [-].
        max_hulls: largest number of convex pieces.
        max_hull_vertices: largest number of vertices of a piece.
        fast: a coarse quick decomposition (fewer tree-search iterations, lower resolution).
        seed: CoACD seed.
    """
    import trimesh

    coacd = _require_coacd()
    m = _clean_surface(Path(textured_obj))
    closed = bool(m.is_watertight)
    com = np.asarray(m.center_mass if closed else m.centroid, float)
    m.apply_translation(-com)
    volume = float(abs(m.volume)) if closed else float(m.convex_hull.volume)
    if mass is None:
        mass = density * volume
    coacd.set_log_level("error")
    opts = {"threshold": threshold, "max_convex_hull": max_hulls, "preprocess_mode": "auto" if not closed else "off",
            "decimate": True, "max_ch_vertex": max_hull_vertices, "seed": seed}
    if fast:
        opts.update(mcts_iterations=30, mcts_nodes=10, resolution=500)
    pieces = coacd.run_coacd(coacd.Mesh(np.asarray(m.vertices), np.asarray(m.faces)), **opts)
    d = Path(out_dir) / name
    d.mkdir(parents=True, exist_ok=True)
    for old in d.glob("collision_*.stl"):
        old.unlink()
    n_vertices = []
    for i, (v, _f) in enumerate(pieces):
        hull = trimesh.convex.convex_hull(np.asarray(v, float))
        hull.export(d / f"collision_{i:02d}.stl")
        n_vertices.append(len(hull.vertices))
    m.export(d / "visual.obj", include_texture=False)
    inertia = np.asarray(m.moment_inertia, float) * (mass / volume) if closed else None
    entry = {
        "ycb_source": str(textured_obj),
        "mass_kg": float(mass),
        "volume_m3": volume,
        "closed_surface": closed,
        "aabb_extents_m": np.asarray(m.extents, float).tolist(),
        "com_in_source_frame_m": com.tolist(),
        "visual_faces": len(m.faces),
        "convex_pieces": len(pieces),
        "convex_piece_vertices": n_vertices,
        "decomposition": f"coacd threshold={threshold} max_convex_hull={max_hulls} max_ch_vertex={max_hull_vertices}" + (" fast" if fast else ""),
    }
    if inertia is not None:
        entry["inertia_at_com_kg_m2"] = inertia.tolist()
    log.info("imported %s: %d pieces, %.4f kg", name, len(pieces), mass)
    return entry


def import_objects(
    ycb_dir: str | Path, out_dir: str | Path, names: list[str] | None = None, density: float = 1000.0, **kwargs
) -> dict[str, dict]:
    """Import YCB objects (all, or ``names``: ``011_banana`` or ``banana``) into ``out_dir``.

    ``objects.json`` in ``out_dir`` is updated (entries of other objects are kept).

    Raises:
        LgpError: ``coacd`` is not installed (names the extra to install).
        InvalidInputError: ``ycb_dir`` is not a YCB folder.
        UnknownNameError: a name that is not in ``ycb_dir`` (lists those that are).
    """
    from lgp_binpick.objects import YCB_FACTS

    _require_coacd()
    found = find_ycb_objects(ycb_dir)
    short = {_YCB_DIR.match(k).group(2): k for k in found}
    if names:
        chosen = []
        for n in names:
            key = n if n in found else short.get(n)
            if key is None:
                raise UnknownNameError("YCB object", n, list(found) + list(short))
            chosen.append(key)
    else:
        chosen = list(found)
    masses = {f["ycb_id"]: f["mass"] for f in YCB_FACTS.values()}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meta_path = out / "objects.json"
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    done = {}
    for key in chosen:
        name = _YCB_DIR.match(key).group(2)
        print(f"import-objects: {key} -> {out / name}", file=sys.stderr)
        entry = import_object(found[key], out, name, masses.get(key), density, **kwargs)
        entry["ycb_id"] = key
        entry["mass_source"] = "YCB published object list (Calli et al. 2015)" if key in masses else f"density {density} kg/m^3"
        meta[name] = entry
        done[name] = entry
    meta_path.write_text(json.dumps(meta, indent=1))
    return done


def run(args: argparse.Namespace) -> int:
    done = import_objects(
        args.ycb, args.out, args.names, args.density, threshold=args.threshold, max_hulls=args.max_hulls,
        max_hull_vertices=args.max_hull_vertices, fast=args.fast, seed=args.seed,
    )
    summary = {"out": str(Path(args.out).resolve()), "objects": {k: {"mass_kg": v["mass_kg"], "convex_pieces": v["convex_pieces"]} for k, v in done.items()}}
    if args.json:
        print_json(summary)
    else:
        for k, v in summary["objects"].items():
            print(f"{k}: {v['convex_pieces']} convex pieces, {v['mass_kg']:.4f} kg")
        print(f"object folder: {summary['out']} (use it with --objects {args.out})")
    return 0
