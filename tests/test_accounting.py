"""The accounting of every sample sent (ddteleop/accounting.py), from the summaries a trial leaves."""

from __future__ import annotations

from ddteleop.accounting import accounting, failure


def summaries(received=1000, first=0, last=None, within=0, sent=1000, links_first=0, links_within=0, command=0):
    """A master that sent ``sent`` master/state and ``command`` master/command samples and a slave
    that sent 30 slave/links, and what the recorder received of them (nothing of the commands)."""
    last = sent - 1 if last is None else last
    rec = {"streams": {
        "master/state": {"master": {"received": received, "first_seq": first, "last_seq": last,
                                    "missing_within": within, "end_sent": sent}},
        "slave/links": {"slave": {"received": 30 - links_first - links_within, "first_seq": links_first,
                                  "last_seq": 29, "missing_within": links_within, "end_sent": 30}}},
        "link_gaps": {"command": {"master/command": {"events": 3, "missing": 7}}},
        "bus_dropped": {"master/state": {"not_msgpack": 4}}}
    return {"recorder": {"service": "recorder", "node": rec, "bus": {"sent": {}}},
            "master": {"service": "master", "bus": {"sent": {"master/state": sent, "master/command": command}}},
            "slave": {"service": "slave", "bus": {"sent": {"slave/links": 30}}}}


def test_every_sample_recorded_is_accounted_for():
    acc = accounting(summaries())
    assert acc["checked"] and acc["unexplained"] == 0 and failure(acc) is None
    assert acc["streams"]["master/state"] == {"sent": 1000, "recorded": 1000, "before_recorder": 0,
                                              "congestion_dropped": 0, "inbox_full": 0, "unexplained": 0,
                                              "rejected": {"not_msgpack": 4}}


def test_samples_before_the_recorder_and_display_drops_are_explained():
    acc = accounting(summaries(received=990, first=10, links_first=2, links_within=3))
    assert acc["unexplained"] == 0
    assert acc["streams"]["master/state"]["before_recorder"] == 10
    assert acc["streams"]["slave/links"]["before_recorder"] == 2
    assert acc["streams"]["slave/links"]["congestion_dropped"] == 3


def test_a_gap_a_lost_tail_a_duplicate_or_a_silent_stream_is_unexplained():
    # a gap in a lossless stream
    acc = accounting(summaries(received=995, within=5))
    assert acc["streams"]["master/state"]["unexplained"] == 5 and "master/state +5" in failure(acc)
    # the tail never received
    acc = accounting(summaries(received=900, last=899))
    assert acc["unexplained"] == 100
    # a duplicate
    acc = accounting(summaries(received=1001))
    assert acc["streams"]["master/state"]["unexplained"] == -1 and acc["unexplained"] == 1
    # a stream the recorder received nothing of (the master's command): all of it lost, not early
    acc = accounting(summaries(command=500))
    assert acc["streams"]["master/command"]["unexplained"] == 500
    assert acc["streams"]["master/command"]["lost_on_link"] == {"command": 7}
    # the conductor's launcher/trial with nothing received
    acc = accounting(summaries(), {"sent": {"launcher/trial": 2}})
    assert acc["streams"]["launcher/trial"]["unexplained"] == 2


def test_the_recorders_full_inbox_explains_its_gaps_and_no_more_and_other_drops_are_listed():
    """The recorder's bus dropped samples as inbox_full (its inbox at its bound): they explain the
    stream's gaps, up to their number, never more (a stranger's drops on the same key are in the
    count too), and still fail the trial (the recording lacks them); every other service's drops
    are listed by service and reason, outside the sum."""
    s = summaries(received=990, within=10)
    s["recorder"]["node"]["bus_dropped"] = {"master/state": {"inbox_full": 10}, "master/command": {"inbox_full": 50}}
    s["slave"]["bus"]["dropped"] = {"master/command": {"second_publisher": 50000, "link_full": 3}}
    acc = accounting(s)
    assert acc["unexplained"] == 0
    assert acc["streams"]["master/state"]["inbox_full"] == 10
    assert failure(acc) == ("samples not recorded, dropped by the recorder's full inbox (a flood on its keys, "
                            "or a recorder far behind): master/state 10")
    # a stranger's 50 dropped, none of the master's missing: nothing to explain, nothing made up
    assert acc["streams"]["master/command"]["inbox_full"] == 0
    assert acc["streams"]["master/command"]["dropped_by"] == {"slave": {"second_publisher": 50000, "link_full": 3}}
    # fewer full-inbox drops than the gap: the rest stays unexplained
    s["recorder"]["node"]["bus_dropped"]["master/state"]["inbox_full"] = 4
    acc = accounting(s)
    assert acc["streams"]["master/state"]["inbox_full"] == 4 and acc["streams"]["master/state"]["unexplained"] == 6
    assert "master/state +6" in failure(acc)


def test_without_a_recorder_summary_nothing_is_checked():
    acc = accounting({"master": {"service": "master", "bus": {"sent": {"master/state": 5}}}})
    assert not acc["checked"] and failure(acc) is None
