"""`python -m tests.netns_agent ARGS`: `python -m agent ARGS` inside its guardian's namespace.

`python -m tests.netns_agent launch JSON` runs `simulator.launcher.run(RunOptions(**JSON))`
with this module as the agent program and prints the summary as one JSON line: the launcher,
world and recorder run where it runs (the router's namespace), every agent in its own.

As the agent program, it reads `--id I`, looks up $MOSQUITO_NETNS_MAP (JSON: id -> [namespace,
the router's endpoint as seen from there]), replaces the `--connect` endpoints with that one
and execs `ip netns exec NAMESPACE python -m agent ...`. Both execs keep the pid, so the
launcher's process group and teardown are those of the agent itself; nothing is left behind.
"""

from __future__ import annotations

import json
import os
import sys


def launch(spec: str) -> None:
    from pathlib import Path

    from agent import lifeline
    from simulator.launcher import RunOptions, run

    lifeline.install()  # started by the test: end with it
    opts = json.loads(spec)
    for k in ("record", "logs", "zenoh_config", "faults", "credentials"):
        if opts.get(k):
            opts[k] = Path(opts[k])
    summary = run(RunOptions(**opts, agent_program=("-m", "tests.netns_agent")))
    print(json.dumps(summary), flush=True)


def main() -> None:
    args = sys.argv[1:]
    if args[:1] == ["launch"]:
        launch(args[1])
        return
    gid = int(args[args.index("--id") + 1])
    out, skip = [], False
    for a in args:
        if skip:
            skip = False
            continue
        if a == "--connect":
            skip = True
            continue
        out.append(a)
    ns, connect = json.loads(os.environ["MOSQUITO_NETNS_MAP"])[str(gid)]
    out += ["--connect", connect]
    os.execvp("ip", ["ip", "netns", "exec", ns, sys.executable, "-m", "agent", *out])


if __name__ == "__main__":
    main()
