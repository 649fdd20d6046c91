from __future__ import annotations

from boiler_ctrl.core.participants import (
    cause_of,
    duplicate_nodes,
    elsewhere,
    foreign_writers,
    occupied,
    second_writers,
)
from boiler_ctrl.core.reasons import ReasonCode


def test_a_writer_other_than_the_graph_s_own_is_foreign_and_named():
    assert foreign_writers("/u/dcs/out/x", ["/u/dcs_bridge"], "/u/dcs_bridge") == []
    found = foreign_writers("/u/dcs/out/x", ["/u/dcs_bridge", "/u/intruder"], "/u/dcs_bridge")
    assert [(f.code, f.participant) for f in found] == [(ReasonCode.FOREIGN_PUBLISHER, "/u/intruder")]
    cause = cause_of(found)
    assert cause is not None and cause.code is ReasonCode.FOREIGN_PUBLISHER
    assert "/u/dcs/out/x" in cause.text and "/u/intruder" in cause.text


def test_a_second_writer_or_node_with_a_graph_node_s_name_is_an_impostor():
    found = foreign_writers("/u/controller/setpoint", ["/u/setpoint", "/u/setpoint"], "/u/setpoint")
    assert [f.code for f in found] == [ReasonCode.DUPLICATE_NODE]
    nodes = [("setpoint", "/u"), ("setpoint", "/u"), ("predictor", "/u"), ("setpoint", "/v"), ("dcs_sim", "/u")]
    dup = duplicate_nodes(nodes, "/u", ("setpoint", "predictor"))
    assert [(f.code, f.participant) for f in dup] == [(ReasonCode.DUPLICATE_NODE, "/u/setpoint")]
    assert "a second node named /u/setpoint" in dup[0].text


def test_a_topic_with_one_of_several_writers_takes_one_and_only_one():
    """The frames come from the graph's one source, whichever it is: two sources are one too many."""
    sources = ["/u/plant_sim", "/u/sensor_replay", "/u/dcs_bridge"]
    assert foreign_writers("/u/plant/frame", ["/u/sensor_replay"], sources) == []
    two = foreign_writers("/u/plant/frame", ["/u/plant_sim", "/u/dcs_bridge"], sources)
    assert [(f.code, f.participant) for f in two] == [(ReasonCode.DUPLICATE_NODE, "/u/dcs_bridge")]
    stranger = foreign_writers("/u/plant/frame", ["/u/plant_sim", "/v/plant_sim"], sources)
    assert [(f.code, f.participant) for f in stranger] == [(ReasonCode.FOREIGN_PUBLISHER, "/v/plant_sim")]


def test_an_occupied_namespace_and_where_the_tags_went():
    nodes = [("setpoint", "/unit2"), ("dcs_bridge", "/unit2"), ("dcs_sim", "/unit2"), ("setpoint", "/")]
    assert occupied(nodes, "/unit2") == ["/unit2/dcs_bridge", "/unit2/setpoint"]
    assert occupied(nodes, "/unit3") == []
    assert occupied([("setpoint", "/")], "/") == ["/setpoint"]
    wanted = [f"/unit2/dcs/in/s{i}" for i in range(4)]
    published = [f"/unit_2/dcs/in/s{i}" for i in range(4)] + ["/unit_2/clock", "/other/dcs/in/s0"]
    assert elsewhere(published, wanted) == ["/unit_2/dcs"]


def test_a_writer_not_yet_discovered_is_said_to_be_one():
    from boiler_ctrl.core.participants import UNKNOWN_NAME, full_name

    assert full_name("_NODE_NAMESPACE_UNKNOWN_", UNKNOWN_NAME) == "a participant whose node name is not yet known"
    assert full_name("/", "setpoint") == "/setpoint"


def test_a_restarted_node_s_lingering_predecessor_is_not_a_second_writer_where_restarts_linger():
    twice = ["/u/optimizer", "/u/optimizer"]
    assert foreign_writers("/u/controller/solution", twice, "/u/optimizer", restarts_linger=True) == []
    assert [f.code for f in foreign_writers("/u/controller/solution", twice, "/u/optimizer")] == [
        ReasonCode.DUPLICATE_NODE
    ]
    sources = ["/u/plant_sim", "/u/dcs_bridge"]
    two = foreign_writers("/u/plant/frame", sources, sources, restarts_linger=True)
    assert [f.code for f in two] == [ReasonCode.DUPLICATE_NODE]  # two sources are still one too many


def test_a_second_writer_of_a_dcs_tag_is_named_whatever_the_dcs_is_called():
    """The DCS's tags have one writer the graph does not know by name: a second name is someone
    else writing plant values, and both are named; the DCS restarting (its name twice) is not."""
    assert second_writers("/dcs/in/coal_feed_01_tph", ["/dcs_sim"]) == []
    assert second_writers("/dcs/in/coal_feed_01_tph", ["/dcs_sim", "/dcs_sim"]) == []
    found = second_writers("/dcs/in/coal_feed_01_tph", ["/intruder", "/dcs_sim"])
    assert [f.code for f in found] == [ReasonCode.FOREIGN_PUBLISHER]
    assert found[0].text == (
        "/dcs/in/coal_feed_01_tph: /dcs_sim and /intruder publish there, where only the plant side's one writer may: stop the other"
    )
