"""The IMAPIP loop: its configuration (:mod:`~lgp_binpick.loop.config`), records
(:mod:`~lgp_binpick.loop.records`), worlds (:mod:`~lgp_binpick.loop.world`) and the loop itself
(:mod:`~lgp_binpick.loop.pipeline`), the one place that wires all stages.

Import the names from their modules (``from lgp_binpick.loop.config import PipelineConfig``) or from
:mod:`lgp_binpick` itself; this package's ``__init__`` imports nothing, so that reading a config does not load
the planners.
"""
