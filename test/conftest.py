"""Shared fixtures: every ROS test runs on localhost discovery in a domain of its own."""

import pytest

from srcseek_ros.ros_env import claim_domain, graph_env


@pytest.fixture
def ros_domain():
    """Claim a domain id for the test and release it afterwards."""
    with claim_domain() as claim:
        yield claim.domain_id


@pytest.fixture
def ros_env(ros_domain):
    """Environment for node processes started by a test (localhost, own domain)."""
    return graph_env(ros_domain)


@pytest.fixture
def in_process_ros(ros_domain, monkeypatch):
    """Confine rclpy used inside the test process itself to this test's domain."""
    monkeypatch.setenv('ROS_DOMAIN_ID', str(ros_domain))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.delenv('ROS_LOCALHOST_ONLY', raising=False)
    yield ros_domain


@pytest.fixture
def ros_context(in_process_ros):
    """Give the test an rclpy context of its own, in its own domain."""
    import rclpy   # here, so that the core's unit tests need no ROS

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


# Fixtures that mean "this test starts real processes over DDS".
_DDS_FIXTURES = {'ros_env', 'ros_domain', 'in_process_ros', 'driver', 'ros_context'}


def pytest_collection_modifyitems(config, items):
    """
    Give tests over real DDS two reruns (pytest-rerunfailures).

    On two shared cores, DDS discovery and delivery timing occasionally starve one process
    of a sample a test needs (a best-effort sample sent while it is stopped, a node stuck
    in DDS teardown).  A real fault fails all three tries; the core's unit tests are
    deterministic and never rerun.  A rerun must redo the work: tests marked
    ``shared_run`` read one graph run shared by their module and are never rerun.
    """
    for item in items:
        if item.get_closest_marker('shared_run'):
            continue  # a rerun would re-read the same run, not redo it: never rerun
        if _DDS_FIXTURES & set(getattr(item, 'fixturenames', ())):
            item.add_marker(pytest.mark.flaky(reruns=2, reruns_delay=1))


def pytest_terminal_summary(terminalreporter):
    """Show why each rerun test failed first (the rerun summary only names it)."""
    reports = terminalreporter.stats.get('rerun', [])
    if not reports:
        return
    terminalreporter.section('first failures of rerun tests')
    for report in reports:
        text = getattr(report, 'longreprtext', '') or str(report.longrepr or '')
        terminalreporter.write_line(f'--- {report.nodeid} ({report.when})')
        terminalreporter.write_line(text[-4000:])
