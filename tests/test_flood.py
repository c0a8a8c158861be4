"""A stranger floods a running trial over Zenoh with valid ``master/command`` samples at 10 kHz:
the slave follows the master alone, the flood is dropped and counted, the queues stay within their
bounds, and the trial runs to its end. What a busy host cannot break only: how late the slave's
ticks are and how much its memory grows under the flood are measured by ``bench/flood.py``
(docs/safety.md, *Bounds*).
"""

import sys
import threading
import time
from pathlib import Path

import pytest

from services.common.delay import line_capacity
from services.common.bus import LinkConfig
from services.common.zenoh_bus import INBOX_MAX
from test_launch import SERVICES, launches, no_orphans  # noqa: F401 - launches is a fixture

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from flood import STRANGER, flood, flood_payloads  # noqa: E402

pytestmark = pytest.mark.zenoh
FLOOD_HZ, FLOOD_S, DELAY_MS = 10_000.0, 2.0, 50.0


def test_a_strangers_10khz_command_flood_never_drives_the_slave_and_stays_within_the_bounds(launches, tmp_path):
    payloads = flood_payloads(int(FLOOD_HZ * FLOOD_S))
    run = launches(tmp_path / "flood", "--no-recorder", condition="nP", duration_s=6.0, delay_ms=DELAY_MS)
    run.wait_for_text("present after", timeout_s=120)
    put = {}
    stranger = threading.Thread(target=lambda: put.update(flood(run.router, run.session, payloads, FLOOD_HZ)))
    stranger.start()
    stranger.join(timeout=120)
    assert not stranger.is_alive() and put["sent"] == len(payloads)
    code = run.wait(timeout_s=120)
    assert code == 0, run.err_text()
    no_orphans(run)

    m = run.metrics()
    assert m["failure"] is None and m["end_reason"].startswith("duration"), m["end_reason"]
    slave, master = m["services"]["slave"], m["services"]["master"]
    bus = slave["bus"]
    print(f"\n{put['sent']} stranger commands at {put['rate_hz']:.0f}/s from {time.strftime('%H:%M:%S', time.localtime(put['start_wall_s']))}: the slave dropped "
          f"{bus['dropped']}, inbox peak {bus['inbox']['peak']}, command line peak {bus['link_bound']['command']}")
    # it heard the stranger, dropped every one of its samples that reached it, and applied none
    assert set(bus["publishers"]["master/command"]) == {"master", STRANGER}
    assert bus["dropped"]["master/command"]["second_publisher"] > 0
    assert set(bus["dropped"]["master/command"]) <= {"second_publisher", "inbox_full"}
    assert slave["node"]["commands_received"] == bus["delivered"]["master/command"] \
        <= master["bus"]["sent"]["master/command"]
    # the flood never entered the command line: ``received`` counts what passed the sole-publisher
    # check, which comes before the line, and it is no more than the master sent
    assert bus["received"]["master/command"] <= master["bus"]["sent"]["master/command"]
    # the queues held no more than their bounds. How many of the master's commands were in flight
    # at once depends on how long a busy host held the slave's loop, so only the bound is asserted
    assert max(bus["inbox"]["peak"].values()) <= INBOX_MAX == bus["inbox"]["max_per_stream"]
    capacity = line_capacity(LinkConfig(delay_ms=DELAY_MS))
    assert bus["link_bound"]["command"]["capacity"] == capacity
    assert 0 < bus["link_bound"]["command"]["peak"] <= capacity
    for name in SERVICES:
        if name != "recorder":
            assert m["services"][name]["stop_cause"] == "stop", name
    assert slave["node"]["non_finite"] == 0 and m["laps"] > 0
