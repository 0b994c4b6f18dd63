import subprocess
import sys
import time

from fact.memory import PeakMemory, tree_memory


def test_peak_memory_counts_a_worker_process():
    before = tree_memory()
    code = "import time; b = bytearray(200 * 2**20); time.sleep(1.0)"  # bytearray writes zeros: resident
    with PeakMemory(every_s=0.05) as mem:
        child = subprocess.Popen([sys.executable, "-c", code])
        child.wait()
    assert mem.peak_bytes - before > 190 * 2**20
    time.sleep(0.1)
    assert tree_memory() - before < 100 * 2**20  # the child has gone, and its memory with it
