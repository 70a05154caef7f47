"""agent/live.py: live parameters are validated like a scenario and rebuild the law."""

from __future__ import annotations

import pytest

from agent.config import load_scenario
from agent.control import law_params
from agent.errors import ConfigError
from agent.live import LiveParams, law_params_for


def test_live_parameters_validate_and_rebuild_the_law():
    s = load_scenario("testbed")
    live = LiveParams.of(s)
    assert live.law(s) == law_params(s)
    live = live.applied(s, "h_des", -0.4, 5).applied(s, "k_avoid", 1.0, 6)
    law = law_params_for(s, live.h_des, dict(live.gains))
    assert law.h_des == -0.4 and law.k_avoid == 1.0
    assert law.u_center == pytest.approx(1.0 + 0.6 * 0.4)  # Section IV-B rule follows h_des
    with pytest.raises(ConfigError, match="eq. \\(3\\)"):
        live.applied(s, "c", 11.0, 7)  # c < u_max / rho_a = 10
    with pytest.raises(ConfigError, match="not newer"):
        live.applied(s, "b", 1.0, 6)
    with pytest.raises(ConfigError, match="cannot be changed live"):
        live.applied(s, "rho_avoid", 1.0, 8)
