"""lfd_nemo.malloc: building a network makes glibc reuse freed memory of every size.

Each case runs in a fresh interpreter (the setting is process-wide, and this process has
built networks already). What it checks is malloc's own count of mmap'd blocks
(``mallinfo2().hblks``) that a 64 MB array adds.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc only")

PROBE = """
import ctypes, json
libc = ctypes.CDLL("libc.so.6")
class Info(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena ordblks smblks hblks hblkhd usmblks "
                                               "fsmblks uordblks fordblks keepcost").split()]
libc.mallinfo2.restype = Info
import numpy as np
from lfd_nemo.malloc import keep_freed_memory
from lfd_nemo.model import SpatialEncoder
SpatialEncoder(1, 4)
before = libc.mallinfo2().hblks
big = np.ones(64 * 2**20, np.uint8)
new = libc.mallinfo2().hblks - before
print(json.dumps({"applied": keep_freed_memory(), "mmapped_blocks": new}))
"""


def _probe(**env: str) -> dict:
    if not hasattr(__import__("ctypes").CDLL("libc.so.6"), "mallinfo2"):
        pytest.skip("no mallinfo2 (glibc < 2.33)")
    clean = {
        k: v for k, v in os.environ.items() if not k.startswith(("MALLOC_", "LFD_NEMO_MALLOC"))
    }
    out = subprocess.run(
        [sys.executable, "-c", PROBE], env={**clean, **env}, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_network_makes_large_arrays_come_from_the_heap():
    assert _probe() == {"applied": True, "mmapped_blocks": 0}


@pytest.mark.parametrize("env", [{"LFD_NEMO_MALLOC": "system"}, {"MALLOC_TRIM_THRESHOLD_": "1"}])
def test_opting_out_or_own_settings_leave_malloc_as_it_is(env):
    r = _probe(**env)
    assert not r["applied"] and r["mmapped_blocks"] == 1  # the 64 MB array is mmap'd
