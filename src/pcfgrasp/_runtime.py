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

import contextlib
import ctypes
import ctypes.util
import glob
import os
import time
from collections.abc import Iterator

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


# -- CPU threads under contention
#
# A robot computer runs other processes (camera driver, controller). When all of torch's OpenMP threads
# cannot run at once, every parallel region waits for a descheduled thread: on two shared cores one plan
# took 5.1-5.5 s with two threads and 0.52 s with one (issue 17). The planner therefore picks its thread
# count per call from the cores that are free at that moment.


def usable_cores() -> int:
    """The number of CPU cores this process may run on (its affinity mask; ``os.cpu_count()`` elsewhere)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def runnable_tasks() -> int | None:
    """Tasks (threads) runnable on the whole machine right now, the calling one included.

    Read from the kernel's instantaneous count (the fourth field of ``/proc/loadavg``, ``running/total``);
    ``None`` where that file does not exist (not Linux).
    """
    try:
        with open("/proc/loadavg") as fh:
            field = fh.read().split()[3]
        return max(1, int(field.split("/")[0]))
    except (OSError, IndexError, ValueError):
        return None


def free_cores(samples: int = 3, interval: float = 0.0005) -> int:
    """Cores not busy with other work right now: usable cores minus the other runnable tasks, at least 1.

    The kernel's runnable count is instantaneous, so it is read ``samples`` times ``interval`` seconds
    apart and the smallest count is used (a process that only just woke up does not take a core away).
    Without ``/proc/loadavg`` every usable core counts as free.

    Args:
        samples: readings (>= 1).
        interval: seconds between readings.
    """
    cores = usable_cores()
    counts = []
    for i in range(max(1, int(samples))):
        if i:
            time.sleep(interval)
        n = runnable_tasks()
        if n is None:
            return cores
        counts.append(n)
    others = min(counts) - 1  # the reading thread itself is runnable
    return int(min(cores, max(1, cores - others)))


def resolve_threads(threads: int) -> int:
    """Thread count for one call: ``threads`` itself when positive, :func:`free_cores` when 0."""
    if threads < 0:
        raise ValueError(f"threads: expected 0 (automatic) or a positive count, got {threads}")
    return int(threads) if threads > 0 else free_cores()


@contextlib.contextmanager
def torch_threads(threads: int) -> Iterator[int]:
    """Run a block with torch's intra-op CPU thread count set for it, restored afterwards.

    Args:
        threads: 0 picks :func:`free_cores` now; a positive count is used as it is.

    Yields:
        The thread count in effect inside the block.
    """
    import torch

    n = resolve_threads(threads)
    previous = torch.get_num_threads()
    if n != previous:
        torch.set_num_threads(n)
    try:
        yield n
    finally:
        if torch.get_num_threads() != previous:
            torch.set_num_threads(previous)
