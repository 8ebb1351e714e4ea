"""Kernel back ends of the subdivision, wavelet and range-coder stages: numba or numpy.

The per-element loops of decoding (paper §3.5: subdivide the base mesh, add the displacements)
are numba kernels, compiled on first use and cached on disk. A process that decodes one small
file pays numba's start-up (its import, which pulls in scipy.linalg for BLAS, and the loading of
every cached kernel: about 0.5 s here) for a few milliseconds of work. Each kernel that the
wavelet and Draco decoders use therefore has a numpy twin in :mod:`nmc.kernels_numpy` with the
same arguments and results, bit for bit (same float operations in the same order; the twins
are tested against the kernels in ``tests/test_kernels.py``).

:func:`backend` selects the twins for a block of code (a :class:`contextvars.ContextVar`, so
threads and async tasks do not see each other's choice)::

    with backend("numpy"):
        mesh = decompress(data)

Outside any selection the kernels run on numba: a process that decodes many files gets the
compiled speed. ``backend("auto")`` lets each decode choose (:func:`choose`): numpy up to
:data:`NUMPY_MAX_VERTICES` output vertices unless numba is already loaded, numba otherwise.
``nmc decompress``, which decodes one file per process, runs under ``"auto"``.
"""

from __future__ import annotations

import contextvars
import functools
import sys
from collections.abc import Iterator
from contextlib import contextmanager

from nmc.errors import ConfigError

__all__ = ["BACKENDS", "NUMPY_MAX_VERTICES", "backend", "choose", "current", "numba_kernel"]

#: Kernel back ends, and ``"auto"``: chosen per decode by :func:`choose`.
BACKENDS = ("numba", "numpy", "auto")

#: Largest decoded vertex count for which :func:`choose` picks numpy in a process that has not
#: loaded numba: above it the compiled kernels' speed outweighs their start-up (the numpy rANS
#: decoder takes about 1 us per coefficient, numba's start-up about 0.5 s).
NUMPY_MAX_VERTICES = 1 << 19

_BACKEND: contextvars.ContextVar[str | None] = contextvars.ContextVar("nmc_kernels",
                                                                      default=None)


def current() -> str:
    """The back end the kernels run on here: ``"numpy"`` where selected, else ``"numba"``."""
    return "numpy" if _BACKEND.get() == "numpy" else "numba"


@contextmanager
def backend(name: str) -> Iterator[None]:
    """Run the enclosed kernels on back end ``name`` (one of :data:`BACKENDS`)."""
    if name not in BACKENDS:
        raise ConfigError(f"kernel back end must be one of {BACKENDS}, got {name!r}")
    token = _BACKEND.set(name)
    try:
        yield
    finally:
        _BACKEND.reset(token)


def choose(n_vertices: int) -> str:
    """The back end of a decode of ``n_vertices`` output vertices: the selected one; under
    ``"auto"`` the rule of the module docstring; numba where nothing is selected."""
    chosen = _BACKEND.get()
    if chosen != "auto":
        return chosen or "numba"
    if "numba" in sys.modules or n_vertices > NUMPY_MAX_VERTICES:
        return "numba"
    return "numpy"


def numba_kernel(fn):
    """Wrap ``fn`` so that it is compiled with ``numba.njit(cache=True)`` on its first call.

    Under ``backend("numpy")`` the call goes to the function of the same name in
    :mod:`nmc.kernels_numpy` instead (a :class:`ConfigError` names a kernel without a twin).
    The kernel may not call other wrapped kernels (they are plain Python until compiled).
    """
    compiled: list = []

    @functools.wraps(fn)
    def call(*args):
        if _BACKEND.get() == "numpy":  # under "auto" a decode selects one before its kernels
            from nmc import kernels_numpy

            twin = getattr(kernels_numpy, fn.__name__, None)
            if twin is None:
                raise ConfigError(f"kernel {fn.__name__} has no numpy back end")
            return twin(*args)
        if not compiled:
            from numba import njit

            compiled.append(njit(cache=True)(fn))
        return compiled[0](*args)

    call.py_func = fn
    return call
