"""verify's fast paths give what the plain ones give: workers, bulk-decoded bodies, the reader.

`logs.verify` checks the agents in forked workers while it re-integrates the world (first as if
every command re-executed, again when one did not); `logs.verify.index` decodes the pose cells
in one merge, each cell a view of its rows; `logs.reader` reads what the mcap library reads.
Each is compared with the plain path on a simulated lockstep run, clean and with defects.
"""

from __future__ import annotations

import json
import math
import struct

import msgpack
import numpy as np
import pytest
from mcap.reader import make_reader

from agent.config import load_scenario, with_overrides
from agent.controller import Bodies
from agent.messages import PoseCell
from logs.reader import open_log
from logs.run import Run
from logs.verify import VERIFIED, verify
from logs.verify.index import _bodies_of
from tests.logs.conftest import rewrite_log
from tests.logs.lockstep import simulate_log


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """A 4-guardian, 1.2 s lockstep run in several chunks."""
    sc = with_overrides(load_scenario("fig5"), {"swarm.n": 4, "timing.duration_s": 1.2})
    path = tmp_path_factory.mktemp("par") / "clean.mcap"
    simulate_log(path, sc, 5, "par", chunk_size=16384)
    return path


def _defective(src, dst):
    """One command's acc off by an ulp (the world check branches), one undecodable command,
    one pose cell without its velocities, one pose x off by an ulp."""
    seen = {"cmd": 0, "pose": 0}

    def alter(m):
        topic = m.topic.split("/")[2]
        if topic not in seen:
            return None
        seen[topic] += 1
        n = seen[topic]
        d = msgpack.unpackb(m.data, raw=False)
        if topic == "cmd" and n == 30:
            d["acc"][0] = math.nextafter(d["acc"][0], math.inf)
        elif topic == "cmd" and n == 70:
            return b"\xc1 not msgpack"
        elif topic == "pose" and n == 40:
            del d["vel"]
        elif topic == "pose" and n == 90:
            (x,) = struct.unpack_from("<d", d["pos"])
            d["pos"] = struct.pack("<d", math.nextafter(x, math.inf)) + d["pos"][8:]
        else:
            return None
        return msgpack.packb(d, use_bin_type=True)

    rewrite_log(src, dst, alter)
    return dst


def _report(path, jobs: int) -> str:
    return json.dumps(verify(open_log(path), jobs), indent=1, sort_keys=True)


def test_workers_report_what_one_process_reports(clean, tmp_path):
    bad = _defective(clean, tmp_path / "bad.mcap")
    assert _report(clean, 2) == _report(clean, 1)
    one = _report(bad, 1)
    assert _report(bad, 2) == one
    report = json.loads(one)
    assert not report["ok"] and report["undecodable_samples"] == 2
    assert report["mismatched_fields"].get("command.acc", 0) >= 1  # the world check re-run


def test_bodies_decoded_at_once_are_those_of_each_cell(clean):
    run = Run(open_log(clean))
    run.load(*VERIFIED)
    cells = {k: s.msg for k, s in run.pose_cells.items()}
    empty = PoseCell.build("world", 999, 0.0, (9, 9), [], [], np.zeros((0, 2)), np.zeros((0, 2)))
    cells[(9, 9, 999)] = empty  # a cell with no bodies
    bulk = _bodies_of(cells)
    assert bulk.keys() == cells.keys()
    for key, pc in cells.items():
        want, got = Bodies.merge([pc]), bulk[key]
        for name in ("ids", "kinds", "pos", "vel"):
            a, b = getattr(want, name), getattr(got, name)
            assert a.dtype == b.dtype and a.shape == b.shape, (key, name)
            assert a.tobytes() == b.tobytes(), (key, name)


def test_the_reader_reads_what_the_mcap_library_reads(clean):
    with open(clean, "rb") as f:
        want = [(c.topic, m.log_time, m.publish_time, m.sequence, m.data)
                for _s, c, m in make_reader(f).iter_messages()]
    got = [(m.topic, m.log_time, m.publish_time, m.sequence, m.data)
           for m in open_log(clean).messages()]
    assert got == want and len(got) > 100
