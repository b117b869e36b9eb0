"""``excentred``: the paper's excentred placement, the same objects centred 10 cm off the bin's mid-axis.

The shift is along -y, towards arm ``a0``, so that one arm reaches most of the objects. Every object is
graspable by some arm where placed and once settled (:mod:`lgp_binpick.graspable`): the others are drawn
again from the seed.
"""

from lgp_binpick.graspable import ungraspable
from lgp_binpick.problem import Problem, make_bin_problem
from lgp_binpick.problem_catalog import register


@register("excentred")
def excentred(seed: int = 0, cell="panda_dual", objects_dir=None, n_objects: int = 10) -> Problem:
    return make_bin_problem("excentred", cell, seed, n_objects, "excentred", (0.0, -0.10), objects_dir=objects_dir,
                            redraw=ungraspable)
