"""Suite-wide: the two tiers, and how ``TEST_WORKERS=2`` shares the tests between two xdist workers.

**Tiers.** ``make test`` runs every test not marked ``slow`` (``pytest -m "not slow"``), within
the 10-minute budget on a 2-core machine; ``make test-slow`` runs the ``slow`` ones: the long
end-to-end reproductions (each walker's robustness report, its sweep, its walks over ROS).
``.ci/run`` runs both, so every test gates a landing; ``make test-all`` is the whole suite in one
run.

**Workers.** ``TEST_WORKERS=2`` runs ``pytest -n 2 --dist loadgroup`` (``make test`` alone is serial).  The modules that start ROS processes carry
``pytestmark = pytest.mark.xdist_group("ros")`` (test_architecture checks it): they run one
test at a time on one worker.  Every other module is a group of its own, so its
module-scoped fixtures (a robustness run, a sweep, a solved table) are computed once, on
one worker, not once per worker.  Without xdist these marks change nothing.
"""
import pytest


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: a long end-to-end test, run by make test-slow and by CI "
                                       "after make test (not by make test)")


@pytest.hookimpl(tryfirst=True)   # before xdist reads the groups
def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))
