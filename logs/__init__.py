"""MCAP logs of a swarm: record (`recorder`), read (`reader`, `run`), replay, verify, analyze,
plot, info, and the Foxglove views (`frames`, `foxglove`, `foxglove_export`, `foxglove_live`,
`animate`). `commands` registers their `mosquito` subcommands; docs/logs.md tells the story."""
