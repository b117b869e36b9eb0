"""``centred``: the paper's centred placement, ten objects (two of each YCB kind) around the bin centre.

Every object is graspable by some arm where placed and once settled (:mod:`lgp_binpick.graspable`): the
others are drawn again from the seed.
"""

from lgp_binpick.graspable import ungraspable
from lgp_binpick.problem import Problem, make_bin_problem
from lgp_binpick.problem_catalog import register


@register("centred")
def centred(seed: int = 0, cell="panda_dual", objects_dir=None, n_objects: int = 10) -> Problem:
    return make_bin_problem("centred", cell, seed, n_objects, "centred", (0.0, 0.0), objects_dir=objects_dir,
                            redraw=ungraspable)
