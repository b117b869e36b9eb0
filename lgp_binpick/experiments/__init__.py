"""The paper's experiments: a registry, a runner, statistics and reporting.

* :mod:`~lgp_binpick.experiments.registry`: each experiment by name, the arms (policy and settings on a
  problem) it runs, and the paper's numbers;
* :mod:`~lgp_binpick.experiments.runner`: its episodes (in worker processes or on Ray), the output folder,
  the journal ``--resume`` continues, and the files it writes;
* :mod:`~lgp_binpick.experiments.stats`: picking rates with bootstrap intervals over bins, failed grasps,
  the four-arm round's success;
* :mod:`~lgp_binpick.experiments.report`: the plots, ``table.md`` and the results page.

``lgp-binpick experiment NAME`` (:mod:`lgp_binpick.commands.experiment`) is the command line over them.
"""
