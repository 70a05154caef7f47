import pytest
from hypothesis import settings

from tests.support import Procs, unique_swarm

# No per-example deadline anywhere: these machines stall for 20-150 ms every few seconds, and a
# property test must fail on its property, never on the clock.
settings.register_profile("mosquito", deadline=None)
settings.load_profile("mosquito")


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
