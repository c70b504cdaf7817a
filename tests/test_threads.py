"""Plans from many threads of one process, from cold: CasADi builds must not overlap."""

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.fast

_COLD_THREADS = """
from concurrent.futures import ThreadPoolExecutor
from pdfbench.models import make
from pdfbench.planning import plan_beta
m = make("cartpole")
cases = [(s, T) for s in (0.5, 3.0, -2.0, 10.0) for T in (0.3, 1.0, 5.0, 10.0, 100.0)]
with ThreadPoolExecutor(8) as ex:
    plans = list(ex.map(lambda c: plan_beta(m, c[0], c[1]), cases * 4))
serial = [plan_beta(m, s, T) for s, T in cases * 4]
assert [(p.success, p.q_max, p.J) for p in plans] == [(p.success, p.q_max, p.J) for p in serial]
print(len(plans))
"""


def test_cold_reference_path_plans_from_eight_threads_do_not_crash(tmp_path):
    # Eight threads building the same checker at once corrupted CasADi's heap
    # ("malloc(): unaligned fastbin chunk detected") before builds took one lock.
    env = {**os.environ, "PDFBENCH_NO_COMPILE": "1", "PDFBENCH_CACHE_DIR": str(tmp_path)}
    for _ in range(2):
        r = subprocess.run(
            [sys.executable, "-c", _COLD_THREADS], env=env, capture_output=True, text=True,
            timeout=600,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr[-2000:]
        assert r.stdout.strip() == "80"
