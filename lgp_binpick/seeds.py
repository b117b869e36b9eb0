"""The seeds of an experiment: which random choices an episode makes is decided by its seed alone."""

from __future__ import annotations


def episode_seed(bin_seed: int, trial: int) -> int:
    """Seed of the policy's choices for trial ``trial`` on bin ``bin_seed``.

    The bin itself is drawn from ``bin_seed`` (the problem's seed); the trial varies the policy's random
    choices on that bin. ``lgp-binpick clear --seed B --trial T`` and ``lgp-binpick experiment`` (bins
    ``0 .. B-1``, trials ``0 .. T-1``) run each episode with this seed, so an episode of an experiment is
    reproduced by ``Pipeline(load_sized_problem(name, B), config, seed=episode_seed(B, T))``.

    Args:
        bin_seed: the problem's seed (the bin) [-].
        trial: the trial on that bin, ``0 <= trial < 1000`` [-].

    Returns:
        ``1000 * bin_seed + trial``.
    """
    return int(bin_seed) * 1000 + int(trial)
