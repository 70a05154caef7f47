import pytest

from tests.support import Procs, unique_swarm


@pytest.fixture
def procs():
    """Real child processes, cleaned up (SIGINT, then SIGKILL of the group) even on failure."""
    p = Procs()
    try:
        yield p
    finally:
        p.close()


@pytest.fixture
def swarm_name(request) -> str:
    """A swarm name of this test's own."""
    return unique_swarm(request.node.name[:20].replace("[", "-").replace("]", "").replace("_", "-"))
