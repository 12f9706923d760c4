"""Suite-wide: how ``TEST_WORKERS=2 make test`` shares the tests between two pytest-xdist workers.

It runs ``pytest -n 2 --dist loadgroup`` (``make test`` alone is serial).  The modules that start ROS processes carry
``pytestmark = pytest.mark.xdist_group("ros")`` (test_architecture checks it): they run one
test at a time on one worker.  Every other module is a group of its own, so its
module-scoped fixtures (a robustness run, a sweep, a solved table) are computed once, on
one worker, not once per worker.  Without xdist these marks change nothing.
"""
import pytest


@pytest.hookimpl(tryfirst=True)   # before xdist reads the groups
def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))
