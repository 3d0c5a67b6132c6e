"""pytest fixtures: a PoCL queue, and a fresh-seeded Oracle per test."""
import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from oracle import Oracle, pocl_queue, skip_unless_ci  # noqa: E402


@pytest.fixture(scope="session")
def queue():
    q = pocl_queue()
    if q is None:
        skip_unless_ci("no OpenCL CPU device (install pocl-opencl-icd)")
    return q


@pytest.fixture
def oracle(queue, request):
    o = Oracle(queue)
    request.node.graf_seed = o.seed
    return o


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    seed = getattr(item, "graf_seed", None)
    if report.failed and seed is not None:
        report.sections.append(("graf seed", f"GRAF_TEST_SEED={seed}"))
