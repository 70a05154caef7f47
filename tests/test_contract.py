"""The contract of a seeded lockstep run: its recorded commands, bit for bit.

Every recorded command of a seeded lockstep run is a function of (scenario, seed, code). A change
that is not meant to alter behaviour must leave these digests as they are; one that is meant to
must say so in its commit and docs, with the numbers before and after, and update them here.
The digest is computed with the mcap and msgpack libraries alone (none of this project's
decoders), over every command payload with its wall-clock `stamp` removed, in sorted order.
"""

from __future__ import annotations

import hashlib
import subprocess
import sys

import msgpack
import pytest
from mcap.reader import make_reader

from tests.support import ROOT, unique_swarm

#: (scenario, agents, seed, duration_s) -> (sha256 of the command payloads, commands)
DIGESTS = {
    ("fig5", 12, 1, 6.0): ("21bb303c807da5d4d1fbcde8def9953652d494c3def17bc106a2e9eb876d3cb7",
                           3600),
    ("testbed", 5, 7, 8.0): ("8704b19500be583e5a359b50859a85c99d1e7b4cbfc90f0cb643453f2278e6b2",
                             2000),
}


def command_digest(path) -> tuple[str, int]:
    rows = []
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages():
            if channel.topic.split("/")[2] != "cmd":
                continue
            fields = msgpack.unpackb(message.data, raw=False, strict_map_key=False)
            fields.pop("stamp")
            rows.append(msgpack.packb(fields, use_bin_type=True))
    return hashlib.sha256(b"".join(sorted(rows))).hexdigest(), len(rows)


@pytest.mark.slow
@pytest.mark.parametrize("run", list(DIGESTS), ids=lambda r: f"{r[0]}-seed{r[2]}")
def test_a_seeded_lockstep_run_records_the_same_commands(run, tmp_path):
    scenario, agents, seed, duration = run
    rec = tmp_path / "run.mcap"
    subprocess.run([sys.executable, "-m", "agent.cli", "run", "--scenario", scenario,
                    "--agents", str(agents), "--seed", str(seed), "--duration", str(duration),
                    "--swarm", unique_swarm("contract"), "--record", str(rec), "--json"],
                   cwd=ROOT, check=True, capture_output=True, timeout=240)
    assert command_digest(rec) == DIGESTS[run]
