"""The compiled solver: :mod:`mount_env._kernel`'s functions, compiled by numba.

Every result the package reports comes from here. The source is the kernel module's, so the
"numpy" backend (the same functions in the interpreter) cannot disagree with it beyond rounding.
Importing this module requires numba.
"""

from __future__ import annotations

import ctypes
import sys
from collections.abc import Callable

import numba as nb
import numpy as np

from . import _kernel

_design_serial = nb.njit(cache=True, error_model="numpy")(_kernel.design_batch)
_design_parallel = nb.njit(cache=True, parallel=True, error_model="numpy")(_kernel.design_batch)
PARALLEL_FROM = 64
"""Below this batch size threads cost more than they save, and on a loaded machine far more."""


_threads_started = False


def _openmp_thread_count() -> tuple[Callable[[], int], Callable[[int], None]] | None:
    """``omp_get_max_threads`` and ``omp_set_num_threads`` of the OpenMP runtime numba's OpenMP
    threading layer uses (None where it cannot be reached)."""
    try:
        from numba.np.ufunc import omppool

        lib = ctypes.CDLL(omppool.__file__)
        return lib.omp_get_max_threads, lib.omp_set_num_threads
    except (ImportError, OSError, AttributeError):
        return None


def _num_threads() -> int:
    """numba's thread count, its threads started without changing anyone else's thread count.

    The first call starts numba's threads; its OpenMP layer then sets OpenMP's thread count for
    the process to numba's (``omp_set_num_threads``), which torch (sharing the runtime) and any
    other OpenMP code then read: a user's ``torch.set_num_threads(1)`` or ``OMP_NUM_THREADS=1``
    became 2. Both are put back; numba's own parallel regions still use numba's threads.
    """
    global _threads_started
    if not _threads_started:
        torch = sys.modules.get("torch")
        torch_threads = torch.get_num_threads() if torch is not None else None
        openmp = _openmp_thread_count()
        openmp_threads = openmp[0]() if openmp is not None else None
        nb.get_num_threads()  # starts the threads
        _threads_started = True
        if openmp is not None and nb.threading_layer() == "omp":
            openmp[1](openmp_threads)
        if torch is not None and torch.get_num_threads() != torch_threads:
            torch.set_num_threads(torch_threads)
    return nb.get_num_threads()


def run(*args: object) -> None:
    """:func:`mount_env._kernel.design_batch` without ``n_chunks``: serial for small batches,
    threaded (a few runs of designs per thread) for large ones."""
    positions = args[0]
    assert isinstance(positions, np.ndarray)
    n_designs = positions.shape[0]
    if n_designs >= PARALLEL_FROM and _num_threads() > 1:
        _design_parallel(*args, min(n_designs, 8 * _num_threads()))
    else:
        _design_serial(*args, 1)


harmonic_peaks = nb.njit(cache=True, error_model="numpy")(_kernel.harmonic_peaks)
stiffness_batch = nb.njit(cache=True, error_model="numpy")(_kernel.stiffness_batch)
