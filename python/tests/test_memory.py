"""10,000 encode calls do not grow the resident set."""

import gc
import sys

import pytest


def _rss_kib():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError("no VmRSS")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/status")
def test_ten_thousand_encodes_do_not_grow_rss(marker_ae, bar):
    x = bar.shapes[7]
    for _ in range(2000):  # warm up allocator pools and caches
        marker_ae.encode(x)
    gc.collect()
    before = _rss_kib()
    for _ in range(10_000):
        marker_ae.encode(x)
    gc.collect()
    grown = _rss_kib() - before
    # a leak of one output array (4 floats + its header, ~130 bytes) per call
    # would be ~1,300 KiB
    assert grown < 512, f"RSS grew by {grown} KiB over 10,000 encodes"
