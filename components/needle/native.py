"""CasADi functions evaluated through their generated C, compiled once into a cached library.

A CasADi call from Python converts its arguments and results between numpy and CasADi's matrix
type: about 50-100 us for the EKF's step and Jacobians, of which the evaluation is a few. The
function's generated C (``CodeGenerator``, the same code path as the needle FMU's C), compiled
with gcc and called through ctypes on preallocated arrays, does the same IEEE operations (``-O2``
without ``-ffast-math``, no fused multiply-add: ``-ffp-contract=off``) in a few microseconds;
``tests/unit/test_needle_model.py`` compares the bits with CasADi's own evaluation.

Libraries are built on first use into ``$NEEDLE_TWIN_CACHE`` (default
``~/.cache/needle-twin``)/``casadi/<name>-<digest>.so``, the digest being over the generated C
and the compiler flags; built under a lock and moved into place, so parallel campaign workers
build it once and never load half a file. Without gcc, or when the build fails,
:func:`compiled_library` returns None and callers keep CasADi's call.
"""

from __future__ import annotations

import ctypes
import fcntl
import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

CC = "gcc"
# -ffp-contract=off: no fused multiply-add (gcc fuses by default where the target has it, as
# aarch64 does), so the bits are CasADi's on every machine
CFLAGS = ("-shared", "-fPIC", "-O2", "-ffp-contract=off")
CACHE_ENV = "NEEDLE_TWIN_CACHE"
_OPTIONS = {"with_header": False, "casadi_real": "double", "casadi_int": "long long"}


def cache_dir() -> Path:
    """Where compiled functions are kept: ``$NEEDLE_TWIN_CACHE`` or ``~/.cache/needle-twin``."""
    root = os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "needle-twin"
    return Path(root) / "casadi"


class NativeFunction:
    """A CasADi function of one dense vector in and one vector out, through its compiled C.

    ``__call__(z)`` returns a fresh dense float64 vector, the value ``np.asarray(function(z))``
    has (structural zeros of the output as +0.0).
    """

    def __init__(self, function: ca.Function, library: ctypes.CDLL):
        if function.n_in() != 1 or function.n_out() != 1:
            raise ValueError(f"{function.name()}: expected one input and one output")
        if not function.sparsity_in(0).is_dense() or function.size2_out(0) != 1:
            raise ValueError(f"{function.name()}: expected a dense input and a column output")
        self.name = function.name()
        self.size_in = function.size1_in(0)
        self.size_out = function.size1_out(0)
        self._rows = np.asarray(function.sparsity_out(0).row(), dtype=np.intp)
        self._in = np.zeros(self.size_in)
        self._nonzeros = np.zeros(function.nnz_out(0))
        double_p = ctypes.POINTER(ctypes.c_double)
        self._arg = (double_p * max(function.sz_arg(), 1))(self._in.ctypes.data_as(double_p))
        self._res = (double_p * max(function.sz_res(), 1))(self._nonzeros.ctypes.data_as(double_p))
        self._iw = (ctypes.c_longlong * max(function.sz_iw(), 1))()
        self._w = (ctypes.c_double * max(function.sz_w(), 1))()
        self._eval = getattr(library, self.name)
        self._eval.restype = ctypes.c_int
        self._eval.argtypes = (
            ctypes.POINTER(double_p),
            ctypes.POINTER(double_p),
            ctypes.POINTER(ctypes.c_longlong),
            ctypes.POINTER(ctypes.c_double),
            ctypes.c_int,
        )
        self._library = library  # keeps the library loaded

    def __call__(self, z: np.ndarray) -> np.ndarray:
        self._in[:] = z
        if self._eval(self._arg, self._res, self._iw, self._w, 0) != 0:
            raise RuntimeError(f"{self.name}: the compiled function failed")
        out = np.zeros(self.size_out)
        out[self._rows] = self._nonzeros
        return out


def _build(source: str, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        c_file = Path(tmp) / "function.c"
        c_file.write_text(source)
        out = Path(tmp) / target.name
        subprocess.run(
            [CC, *CFLAGS, "-o", str(out), str(c_file), "-lm"],
            check=True,
            capture_output=True,
        )
        os.replace(out, target)


_LIBRARIES: dict[tuple[str, str], ctypes.CDLL | None] = {}


def _load(target: Path, name: str) -> ctypes.CDLL:
    library = ctypes.CDLL(str(target))
    getattr(library, name)  # AttributeError: a cached file that is not this function's
    return library


def compiled_library(function: ca.Function) -> ctypes.CDLL | None:
    """The compiled C of ``function`` (built, or taken from the cache; loaded once per process),
    or None when that is not possible (no gcc, a failed build). Make a :class:`NativeFunction`
    of it per caller: each has its own buffers.

    A cached file that does not load, or lacks the function, is built again once. Processes that
    start together (pytest-xdist workers, campaign workers) build it once: the build holds a lock
    next to the file."""
    name = function.name()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            generator = ca.CodeGenerator(f"{name}.c", _OPTIONS)
            generator.add(function)
            source = Path(generator.generate(tmp + os.sep)).read_text()
    except (OSError, RuntimeError):
        return None
    digest = hashlib.sha256((source + "\0" + " ".join((CC, *CFLAGS))).encode()).hexdigest()
    key = (name, digest)
    if key not in _LIBRARIES:
        _LIBRARIES[key] = None
        try:
            target = cache_dir() / f"{name}-{digest[:16]}.so"
            target.parent.mkdir(parents=True, exist_ok=True)
            with open(target.with_suffix(".lock"), "a") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                if target.exists():
                    try:
                        _LIBRARIES[key] = _load(target, name)
                    except (OSError, AttributeError):
                        target.unlink(missing_ok=True)
                if _LIBRARIES[key] is None:
                    _build(source, target)
                    _LIBRARIES[key] = _load(target, name)
        except (OSError, AttributeError, subprocess.CalledProcessError):
            _LIBRARIES[key] = None
    return _LIBRARIES[key]
