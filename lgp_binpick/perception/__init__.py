"""Perception: GR-ConvNet grasp detection from the overhead depth camera, its data and training.

The torch settings every network pass takes (:data:`DTYPES`, :func:`check_torch_settings`) live here, free of
torch, so that the command line can name and check them without loading it.
"""

from __future__ import annotations

from lgp_binpick.errors import InvalidInputError, UnknownNameError

#: number formats of the network's passes: ``fp32`` (the default) or ``bf16``
#: (bf16 autocast: faster where the CPU computes bf16 natively, AVX512-BF16 or AMX, with other numbers; only
#: when asked for, never chosen from the CPU)
DTYPES = ("fp32", "bf16")


def check_torch_settings(threads: int, dtype: str) -> None:
    """Raise for a torch thread count that is not an integer >= 1 or a dtype not in :data:`DTYPES`.

    Raises:
        InvalidInputError: ``threads`` not an integer >= 1.
        UnknownNameError: ``dtype`` not one of :data:`DTYPES` (lists them).
    """
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise InvalidInputError(f"threads (torch CPU threads) must be an integer >= 1, got {threads!r}")
    if dtype not in DTYPES:
        raise UnknownNameError("dtype", dtype, DTYPES)
