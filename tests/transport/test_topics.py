"""common.topics: one registry, namespaced keys, QoS rules (no BLOCK at control priority)."""

import pytest

from common.messages import UGVMotionEstimate
from common.topics import CONTROL_PRIORITIES, TOPICS, QoS, Topic, check_registry, liveliness_key, topic


def test_motion_key_is_namespaced_by_fleet_and_robot():
    t = topic("ugv_motion")
    assert t.key("fleetA", "ugv7") == "copa/fleetA/ugv/ugv7/motion"
    assert t.key_any_robot("fleetA") == "copa/fleetA/ugv/*/motion"
    assert t.msg_type is UGVMotionEstimate and t.rate_hz == 50.0
    assert liveliness_key("fleetA", "ugv", "ugv7") == "copa/fleetA/alive/ugv/ugv7"


@pytest.mark.parametrize("bad", ["a/b", "", "x*", "a b", "**"])
def test_ids_must_be_one_chunk(bad):
    with pytest.raises(ValueError, match="must match"):
        topic("ugv_motion").key("fleet", bad)


def test_control_topics_drop_and_express():
    control = [t for t in TOPICS.values() if t.qos.priority in CONTROL_PRIORITIES]
    assert {t.name for t in control} >= {"ugv_motion", "ugv_encoders"}
    for t in control:
        assert t.qos.congestion == "drop" and t.qos.express, t.name
    assert not [t for t in TOPICS.values() if t.qos.congestion == "block" and t.qos.priority in CONTROL_PRIORITIES]


def test_registry_rejects_block_at_control_priority_and_duplicates():
    bad = Topic("x", "copa/{fleet}/ugv/{robot}/x", UGVMotionEstimate, 50.0, QoS("real_time", "block", True))
    with pytest.raises(ValueError, match="control priority"):
        check_registry([bad])
    slow = Topic("y", "copa/{fleet}/ugv/{robot}/y", UGVMotionEstimate, 50.0, QoS("data", "block", False))
    with pytest.raises(ValueError, match="block"):
        check_registry([slow])
    ok = Topic("z", "copa/{fleet}/ugv/{robot}/z", UGVMotionEstimate, 50.0)
    with pytest.raises(ValueError, match="duplicate"):
        check_registry([ok, ok])


def test_unknown_topic_lists_known_names():
    with pytest.raises(KeyError, match="ugv_motion"):
        topic("nope")
