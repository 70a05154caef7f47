"""Guardian agent and the pure core of mosquito-swarm.

After Shishika & Paley, "Mosquito-Inspired Swarming for Decentralized Pursuit with Autonomous
Vehicles". This package is what runs on a vehicle's onboard computer: the pure core (theory,
control law, perception rules, configuration, wire schemas) plus the agent node. The other
packages (simulator, ground_station, logs) import it; it imports none of them.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("mosquito-swarm")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"
