"""Example mosquito-swarm plug-ins (docs/strategies.md, "A worked example").

- `sprint` (group ``mosquito.intruders``): an intruder that flies straight until it senses a
  guardian, then accelerates along its course up to `boost` times its speed;
- `ring` (group ``mosquito.laws``): a swarming law, a damped spring to a circle of radius R
  flown at a set speed, with an optional tangential spacing term between teammates.
"""
