"""Live parameters: gains changed while the swarm flies (Fig. 8b varies h_des in flight).

Pure. A `Param` message names one gain and a value; an agent applies it from its next tick and
records, in every command, the `param_seq` of the last change and the gains in force
(`Command.h_des`, `Command.gains`), so `mosquito verify` rebuilds the exact `LawParams` with
`law_params_for`. A change is validated like a scenario (eq. (3) still bounds c) and refused
with a `ConfigError` otherwise; the agent counts refusals.

Gains that would change the pose-cell grid (rho_avoid, and the perception ranges) are not live:
every process of a swarm must agree on the cells. The sense range and the cells therefore stay
those of the scenario file; a live k_avoid only scales eq. (14) inside it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType

from agent.config import Scenario, with_overrides
from agent.control import LawParams, law_params
from agent.errors import ConfigError

#: gains of `[gains]` that `mosquito param` may change while flying
LIVE_GAINS = ("h_des", "c", "b", "k_center", "u_center", "u_center_per_h", "k_damp", "r_max",
              "k_avoid", "k_align")


@dataclass(frozen=True)
class LiveParams:
    """The live parameters in force: h_des and other gain overrides, and the last sequence."""

    h_des: float | None
    gains: MappingProxyType = field(default_factory=lambda: MappingProxyType({}))
    """overrides of gains other than h_des, name -> value"""
    seq: int = 0
    """sequence number of the last change applied (0: the scenario's values)"""

    @staticmethod
    def of(scenario: Scenario) -> LiveParams:
        return LiveParams(h_des=scenario.gains.h_des)

    def applied(self, scenario: Scenario, name: str, value: float | None, seq: int
                ) -> LiveParams:
        """These parameters with `name = value`; raise ConfigError if refused."""
        if name not in LIVE_GAINS:
            raise ConfigError(
                f"parameter {name!r} cannot be changed live; live gains are "
                f"{', '.join(LIVE_GAINS)}")
        if seq <= self.seq:
            raise ConfigError(f"parameter {name} seq {seq} is not newer than {self.seq}")
        if value is None and name != "h_des":
            raise ConfigError(f"parameter {name} needs a number (only h_des may be none)")
        gains = dict(self.gains)
        h_des = self.h_des
        if name == "h_des":
            h_des = value
        else:
            gains[name] = float(value)
        law_params_for(scenario, h_des, gains)  # validates (eq. (3), signs, ...)
        return LiveParams(h_des=h_des, gains=MappingProxyType(gains), seq=int(seq))

    def law(self, scenario: Scenario) -> LawParams:
        return law_params_for(scenario, self.h_des, self.gains)


def law_params_for(scenario: Scenario, h_des: float | None, gains: dict | MappingProxyType
                   ) -> LawParams:
    """The LawParams an agent used, from a command's `h_des` and `gains` (its provenance)."""
    if gains:
        try:
            scenario = with_overrides(scenario, {f"gains.{k}": v for k, v in gains.items()})
        except ConfigError as exc:
            raise ConfigError(f"live gains {dict(gains)} refused: {exc}") from None
    return law_params(scenario, h_des)
