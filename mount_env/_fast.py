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
forces_batch = nb.njit(cache=True, error_model="numpy")(_kernel.forces_batch)


@nb.njit(cache=True, error_model="numpy")
def one_design(
    design: np.ndarray,
    n_mounts: int,
    k_local: np.ndarray,
    first_lead: int,
    real: np.ndarray,
    imag: np.ndarray,
    balance_scale: float,
    engine_forces: np.ndarray,
    multipliers: np.ndarray,
    mass: np.ndarray,
    omega_base: np.ndarray,
    beta: np.ndarray,
    cos_table: np.ndarray,
    sin_table: np.ndarray,
    newton_steps: int,
    want_forces: bool,
    out: np.ndarray,
) -> bool:
    """The serial kernel on one design vector (d,), laid out as ``DesignSpace.split`` reads it.

    Writes K, D_i and P_i into ``out`` (36 + 2 n_m,) and returns whether they are all finite
    (P_i only with ``want_forces``) and the design is. The copies, checks and the force harmonics
    (:func:`mount_env._kernel.design_forces`, from the lead angles at ``first_lead``) that a batch
    of one would cost a few microseconds each in Python happen here instead; the arithmetic is
    ``forces_batch``'s and ``design_batch``'s.
    """
    for index in range(design.shape[0]):
        if not np.isfinite(design[index]):
            return False
    n_cylinders = real.shape[0] // 2
    forces = np.empty((1, real.shape[1], 6), dtype=np.complex128)
    _kernel.design_forces(
        design[first_lead : first_lead + n_cylinders],
        real,
        imag,
        balance_scale,
        engine_forces,
        forces[0],
    )
    positions = np.empty((1, n_mounts, 3))
    angles = np.empty((1, n_mounts, 3))
    for m in range(n_mounts):
        for c in range(3):
            positions[0, m, c] = design[3 * m + c]
            angles[0, m, c] = design[3 * n_mounts + 3 * m + c]
    stiffness = np.empty((1, 6, 6))
    peaks = np.empty((1, n_mounts))
    force_peaks = np.empty((1, n_mounts))
    q = np.empty((0, forces.shape[1], 6), dtype=np.complex128)
    _design_serial(
        positions,
        angles,
        k_local,
        forces,
        multipliers,
        mass,
        omega_base,
        beta,
        cos_table,
        sin_table,
        newton_steps,
        want_forces,
        False,
        stiffness,
        peaks,
        force_peaks,
        q,
        None,
        None,
        None,
        None,
        None,
        1,
    )
    finite = True
    for i in range(6):
        for j in range(6):
            out[6 * i + j] = stiffness[0, i, j]
            finite = finite and np.isfinite(stiffness[0, i, j])
    for m in range(n_mounts):
        out[36 + m] = peaks[0, m]
        out[36 + n_mounts + m] = force_peaks[0, m] if want_forces else 0.0
        finite = finite and np.isfinite(peaks[0, m])
        finite = finite and (not want_forces or np.isfinite(force_peaks[0, m]))
    return finite
