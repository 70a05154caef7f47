"""Swarming laws: the bracket of eq. (13) a guardian flies before it detects an intruder. Pure.

Eq. (13) is a_i = (1 - lambda_i) S_i + lambda_i F_pursuit + F_avoid. The paper's swarming term
is S_i = F_center + F_damp + F_angular (eqs. 9, 15, 16), the built-in law ``paper``, which
`agent.control.guardian_accel` computes itself (bit for bit what it always computed). A
`SwarmLaw` registered under the entry-point group ``mosquito.laws`` replaces S_i; the pursuit
(eq. 5), the avoidance (eq. 14), the phase switch (A2) and the vehicle's saturation (A3) stay
as they are. A scenario names it in `[swarm] law = "name"`, with its parameters in
`[swarm] law_params`. It then runs unchanged wherever eq. (13) runs: the agent processes (and
so on hardware), `mosquito verify` (which re-runs `agent.controller.decide`), and the Monte
Carlo engines (`simulator.batch`, `simulator.multi`), because all of them call
`guardian_accel`. See docs/strategies.md.

A law's `accel(r, v, nb, p, params)` gets the guardian's position and velocity, (..., 2), the
teammates it perceives (`Neighbours`: (..., M, 2) positions and velocities and a (..., M) mask;
None unless the law sets `neighbours = True`), the resolved gains `p` (`LawParams`) and its
own parameters, and returns S_i, (..., 2) [m/s^2]. It must broadcast over the leading axes:
the Monte Carlo engine calls it for (trials x guardians) at once. A law with a `bind` gets its
parameters resolved against the scenario once, where the scenario is loaded.

The law ``shape`` (beyond the paper, `agent.shape_law`) ships with the project but is registered
only by its entry point, as any plug-in is: it is built on `agent.control`, which imports this
module, so it cannot be one of the `BUILTIN` ones found without the project installed.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from agent.errors import ConfigError
from agent.plugins import NoParams, build_params, find, load_group

#: the entry-point group of swarming laws
GROUP = "mosquito.laws"


@dataclass(frozen=True)
class Neighbours:
    """The bodies a guardian perceives for its law, (..., M, 2) each, and a (..., M) mask of
    its teammates among them."""

    pos: np.ndarray
    vel: np.ndarray
    mask: np.ndarray


@dataclass(frozen=True)
class SwarmLaw:
    """A swarming law, as registered under ``mosquito.laws``."""

    name: str
    summary: str
    """one line for `mosquito strategies`"""
    accel: Callable[..., np.ndarray] | None
    """(r, v, neighbours or None, LawParams, params) -> S_i (..., 2); None: the paper's own,
    computed by `agent.control.guardian_accel`"""
    params: type = NoParams
    """a frozen dataclass that `[swarm] law_params` is built into"""
    neighbours: bool = False
    """whether `accel` reads the perceived teammates"""
    bind: Callable[[Any, Any], Any] | None = None
    """(params, scenario) -> what `accel` gets as its params (e.g. an orbit's shape turned into
    its targets), run once by `resolve`; None: the params as built"""


PAPER = SwarmLaw("paper", "eq. (13)'s bracket: F_center + F_damp + F_angular (eqs. 9, 15, 16)",
                 None)



BUILTIN: dict[str, SwarmLaw] = {PAPER.name: PAPER}


@functools.cache
def registry():
    """Every swarming law installed, by name."""
    return load_group(GROUP, SwarmLaw, BUILTIN)


def law(name: str) -> SwarmLaw:
    """The law called `name`, or a ConfigError listing those installed."""
    return find(GROUP, registry(), name, "swarming law")


def resolve(scenario) -> tuple[SwarmLaw | None, Any]:
    """(the scenario's law, its parameters); (None, None) for the paper's own."""
    w = scenario.swarm
    found = law(w.law)
    params = build_params(found.params, w.law_params, "swarm.law_params")
    if found.accel is None:
        if w.law_params:
            raise ConfigError(f"swarm.law_params: the law {w.law!r} takes no parameters")
        return None, None
    if found.bind is not None:
        params = found.bind(params, scenario)
    return found, params
