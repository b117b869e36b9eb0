"""Example 05: detect grasps in a cluttered bin with GR-ConvNet and draw them on the depth image.

The bin (the ``centred`` problem: ten stand-in objects) is settled in MuJoCo and seen by the cell's
overhead camera (GL-free ray casting); the shipped depth-only GR-ConvNet predicts quality, angle and width
maps; the top-k peaks become world-frame grasps. The picture shows the depth image with each grasp as its
rectangle (the fingers close along the long side) and the network's quality map beside it.

    python examples/05_detect_grasps.py --out grasps.png          # k = 5
    python examples/05_detect_grasps.py --test                    # fast check, writes to a temp folder
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="detected_grasps.png", help="PNG to write")
    ap.add_argument("--seed", type=int, default=0, help="problem seed")
    ap.add_argument("--k", type=int, default=5, help="number of grasps")
    ap.add_argument("--checkpoint", default=None, help="our checkpoint (default: the shipped one)")
    ap.add_argument("--test", action="store_true", help="fast mode: four objects, three grasps, temp output")
    args = ap.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from lgp_binpick import GraspDetector, load_problem, make_bin_problem
    from lgp_binpick.commands.grasp_sim import render_bin_sim
    from lgp_binpick.pinhole import DepthImage

    if args.test:
        problem = make_bin_problem("centred", "panda_dual", seed=args.seed, n_objects=4)
        k, out = 3, Path(tempfile.mkdtemp()) / "detected_grasps.png"
    else:
        problem = load_problem("centred", seed=args.seed)
        k, out = args.k, Path(args.out)
    rendered = render_bin_sim(problem)
    cell = problem.cell
    image = DepthImage(rendered.depth, cell.camera)
    detector = GraspDetector.from_checkpoint(cell, args.checkpoint)
    detector.warmup()
    result = detector.detect(image, k=k, owner=rendered.owner)

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6))
    axes[0].imshow(
        image.depth, cmap="viridis_r", vmin=float(np.nanmin(image.depth)), vmax=float(np.nanmax(image.depth))
    )
    axes[0].set_title(f"depth [m], top {len(result.grasps)} grasps")
    for i, det in enumerate(result.detections):
        rect = detector.crop.rect_to_image(det.rect)
        c = rect.corners()
        poly = np.vstack([c, c[:1]])
        axes[0].plot(poly[:, 1], poly[:, 0], "r-" if i == 0 else "w-", lw=1.5)
        axes[0].text(rect.col + 4, rect.row - 4, f"{i + 1}: {det.quality:.2f}", color="w", fontsize=7)
    axes[1].imshow(result.maps.quality, vmin=0, vmax=1, cmap="magma")
    axes[1].set_title("network quality map (bin crop)")
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)

    print(f"forward pass {1000 * result.inference_s:.1f} ms, detection {1000 * result.total_s:.1f} ms")
    for i, g in enumerate(result.grasps):
        print(
            f"grasp {i + 1}: position {np.round(g.position, 3).tolist()} m, yaw {math.degrees(g.yaw):.0f} deg, "
            f"width {1000 * g.width:.0f} mm, quality {g.quality:.2f}, object {g.object_id}"
        )
    print(f"wrote {out}")
    if args.test and not out.is_file():
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
