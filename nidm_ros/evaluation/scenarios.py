"""
The distribution-shift suite: named worlds as overrides of the world's configuration.

A scenario is a set of dotted-key overrides of `SimConfig` (the keys `nidm simulate --set` takes),
applied with `nidm_ros.sim.config.with_overrides` on top of the configuration the models were
trained in; further `key=value` overrides go on top of the scenario. So a scenario changes only
what it names, and every name is checked by the one override parser of the world's package.

  default        the training world: N ∈ {4, 5, 6, 7} vehicles, one on-ramp car, ψ ~ U(0, 1)
  dense          N ∈ {10, 11, 12}: eight to ten predicted drivers per episode
  two_ramp_cars  two on-ramp cars, 25 m apart (scenario.ramp_spacing)
  aggressive     aggressive drivers only, ψ ~ U(0.8, 1)
  timid          timid drivers only, ψ ~ U(0, 0.2)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Iterable, Mapping

from nidm_ros.sim.config import ConfigError, parse_override, SimConfig, with_overrides


@dataclass(frozen=True)
class Scenario:
    """A named shift of the world: overrides of the base configuration."""

    name: str
    description: str
    overrides: Mapping[str, Any] = field(default_factory=dict)
    """Dotted keys of SimConfig to values, e.g. {'scenario.vehicle_counts': [10, 11, 12]}."""


SCENARIOS: Mapping[str, Scenario] = MappingProxyType({s.name: s for s in (
    Scenario('default', 'the training world'),
    Scenario('dense', 'dense traffic, N in {10, 11, 12} vehicles', {'scenario.vehicle_counts': [10, 11, 12]}),
    Scenario('two_ramp_cars', 'two on-ramp cars', {'scenario.ramp_vehicles': 2}),
    Scenario('aggressive', 'aggressive drivers only, psi in [0.8, 1]',
             {'drivers.aggressiveness_low': 0.8, 'drivers.aggressiveness_high': 1.0}),
    Scenario('timid', 'timid drivers only, psi in [0, 0.2]',
             {'drivers.aggressiveness_low': 0.0, 'drivers.aggressiveness_high': 0.2}),
)})
"""Every named scenario, in the order the report lists them."""


def scenario_config(name: str, base: SimConfig = SimConfig(),
                    overrides: Iterable[str] | Mapping[str, Any] = ()) -> SimConfig:
    """
    Build the world of a named scenario, with further overrides on top.

    :param name: a key of SCENARIOS.
    :param base: the configuration the scenario shifts (the models' training world).
    :param overrides: `key=value` strings (as `--set` takes them) or a mapping of dotted keys;
        applied after the scenario's own, so they win where both name a key.
    :return: the validated configuration.
    :raises ConfigError: for an unknown scenario, key or value (one line, naming the known ones).
    """
    if name not in SCENARIOS:
        raise ConfigError(f'unknown scenario {name!r}; known: {", ".join(SCENARIOS)}')
    extra = dict(overrides) if isinstance(overrides, Mapping) else dict(parse_override(o) for o in overrides)
    return with_overrides(base, {**SCENARIOS[name].overrides, **extra})
