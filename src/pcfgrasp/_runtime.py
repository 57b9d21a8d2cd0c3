"""Process-level performance settings applied by pcfgrasp's entry points.

PointNet++-style networks allocate and free many mid-sized tensors per step. With glibc's default
malloc, freed blocks above the (dynamic) mmap threshold go back to the kernel and are faulted in again on
the next step, which makes every training step much slower (``docs/measurements.md``, section "Memory
allocator"). pcfgrasp's CLI calls :func:`tune_allocator` at start-up, which

0. when it is the console script's own process (not a library call) and tcmalloc is installed but not
   loaded, restarts itself once with tcmalloc in ``LD_PRELOAD`` (:func:`reexec_with_tcmalloc`);
1. does nothing when tcmalloc/jemalloc is already preloaded (``LD_PRELOAD``) or when the user set
   ``PCFGRASP_NO_MALLOC_TUNING=1``;
2. otherwise raises glibc's ``M_MMAP_THRESHOLD`` and ``M_TRIM_THRESHOLD`` with ``mallopt`` so that freed
   memory stays in the process and is reused.

Preloading tcmalloc yourself (``LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libtcmalloc_minimal.so.4``, Debian
package ``libtcmalloc-minimal4``) is slightly faster still; :func:`tcmalloc_path` finds it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import glob
import os

# glibc mallopt parameter numbers (malloc.h).
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3

_TUNED = False


def tcmalloc_path() -> str | None:
    """Return the path of an installed tcmalloc shared library, or ``None`` if there is none."""
    patterns = [
        "/usr/lib/*-linux-gnu/libtcmalloc_minimal.so*",
        "/usr/lib/*-linux-gnu/libtcmalloc.so*",
        "/usr/lib/libtcmalloc_minimal.so*",
        "/usr/local/lib/libtcmalloc*.so*",
    ]
    for pattern in patterns:
        hits = sorted(glob.glob(pattern))
        if hits:
            return hits[0]
    return None


def allocator_preloaded() -> bool:
    """True when a replacement allocator (tcmalloc, jemalloc, mimalloc) is in ``LD_PRELOAD``."""
    preload = os.environ.get("LD_PRELOAD", "")
    return any(name in preload for name in ("tcmalloc", "jemalloc", "mimalloc"))


def tune_allocator(mmap_threshold: int = 1 << 30, trim_threshold: int = 1 << 31) -> str:
    """Make glibc malloc keep freed memory for reuse (idempotent).

    Args:
        mmap_threshold: bytes; allocations below this come from the heap instead of fresh mmaps.
            glibc caps it at 32 MiB on 64-bit systems (``HEAP_MAX`` / 2); larger values are clamped by us.
        trim_threshold: bytes of free memory at the top of the heap before glibc returns it to the kernel.

    Returns:
        A short description of what was done: ``"preloaded"``, ``"disabled"``, ``"mallopt"`` or
        ``"unavailable"`` (not glibc).
    """
    global _TUNED
    if os.environ.get("PCFGRASP_NO_MALLOC_TUNING") == "1":
        return "disabled"
    if allocator_preloaded():
        return "preloaded"
    if _TUNED:
        return "mallopt"
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return "unavailable"
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    ok1 = mallopt(_M_MMAP_THRESHOLD, min(int(mmap_threshold), 32 * 1024 * 1024))
    ok2 = mallopt(_M_TRIM_THRESHOLD, min(int(trim_threshold), 2**31 - 1))
    _TUNED = bool(ok1 and ok2)
    return "mallopt" if _TUNED else "unavailable"


def reexec_with_tcmalloc(argv: list[str]) -> None:
    """Replace the current process by ``python -m pcfgrasp *argv`` with tcmalloc preloaded.

    Returns without doing anything when tcmalloc is not installed, another allocator is already preloaded,
    the process was already restarted once, or ``PCFGRASP_NO_MALLOC_TUNING=1`` is set.

    Args:
        argv: the command-line arguments after the program name.
    """
    import sys

    if os.environ.get("PCFGRASP_NO_MALLOC_TUNING") == "1" or os.environ.get("PCFGRASP_REEXECED") == "1":
        return
    lib = tcmalloc_path()
    if lib is None or allocator_preloaded():
        return
    env = dict(os.environ)
    env["LD_PRELOAD"] = (lib + " " + env.get("LD_PRELOAD", "")).strip()
    env["PCFGRASP_REEXECED"] = "1"
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        os.execve(sys.executable, [sys.executable, "-m", "pcfgrasp", *argv], env)
    except OSError:
        return  # keep running with glibc malloc (tuned by mallopt)
