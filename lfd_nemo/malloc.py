"""Keep freed memory for reuse: glibc's malloc would hand large tensors back to the kernel.

A training step at 90x120 allocates 35 MB per activation (61 MB at 120x160, where the
bundled cable trains), a detection batch of 256 frames at 60x80 79 MB. glibc serves every
allocation above its mmap threshold (at most 32 MB) with a fresh ``mmap`` and returns it
with ``munmap`` when freed, so each such tensor is paid again in page faults on first touch:
on a 2-core fp32 machine a ReLU over 35 MB took 17 ms this way and 2.2 ms from reused
memory, and a default cable detector trained in 281 s instead of 566 at 90x120
(docs/method.md, Speed). `keep_freed_memory` tells malloc to use its heap for every size and
not to shrink it, so freed activations are reused by the next step. Only where the memory
comes from changes: the study's detectors came out the same bit for bit.

The cost is that a process keeps the memory it has freed (its peak stays resident until it
exits; measured peaks are 10-15 % higher). ``LFD_NEMO_MALLOC=system`` leaves malloc as it
is, and so does any ``MALLOC_*`` setting of one's own in the environment.
"""

from __future__ import annotations

import ctypes
import logging
import os
import sys

logger = logging.getLogger(__name__)

# mallopt parameters (glibc's malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_MAX = -4
TRIM_THRESHOLD = 2**31 - 1  # bytes of free heap top kept before shrinking (mallopt takes an int)
OWN_SETTINGS = ("MALLOC_MMAP_MAX_", "MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")

_applied: bool | None = None  # None: not tried yet


def keep_freed_memory() -> bool:
    """Make glibc's malloc reuse freed memory of every size (module docstring); once per
    process, later calls return the first one's result.

    Returns:
        True if malloc was set so; False where it was left as it is (not Linux with glibc,
        ``LFD_NEMO_MALLOC=system``, or ``MALLOC_*`` settings in the environment).
    """
    global _applied
    if _applied is None:
        _applied = _apply()
    return _applied


def _apply() -> bool:
    if os.environ.get("LFD_NEMO_MALLOC") == "system" or any(k in os.environ for k in OWN_SETTINGS):
        return False
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")  # glibc's soname (musl's has none: OSError)
        mallopt = libc.mallopt
        libc.gnu_get_libc_version  # noqa: B018 - only glibc has it (musl has mallopt as a stub)
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    # mallopt returns 1 on success; never use mmap, never shrink the heap
    ok = mallopt(M_MMAP_MAX, 0) == 1 and mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
    if not ok:
        logger.debug("mallopt refused; malloc left as it is")
    return ok
