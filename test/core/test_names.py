"""Name lists in messages: a few names and a count."""

from boiler_ctrl.core.names import name_list


def test_a_long_list_is_cut_to_a_few_names_and_a_count():
    names = [f"signal_{i:02d}" for i in range(49)]
    assert name_list(names) == "'signal_00', 'signal_01', 'signal_02', 'signal_03', 'signal_04' and 44 more"
    assert name_list(names[:2]) == "'signal_00', 'signal_01'"
    assert name_list([]) == "none"
