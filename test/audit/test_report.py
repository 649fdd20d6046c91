"""What a disruption explains (audit/report.py): a lost message is a gap only near a disruption of
a node that could lose it, and a failure anywhere else, however often the graph restarted."""

from __future__ import annotations

from boiler_ctrl.audit.report import (
    LOST_DECISION,
    LOST_SOLUTION,
    REACH_AFTER_TICKS,
    REACH_BEFORE_TICKS,
    AuditReport,
    Node,
)

TICK_NS = 432 * 10**9


def _settled(node: Node, lost_at: int, by: frozenset[Node], complete: bool = True) -> AuditReport:
    """A restart of ``node`` between ticks 49 and 50 of a 100-tick recording, and a message lost at
    tick ``lost_at`` that ``by`` could lose."""
    report = AuditReport(run_dir="synthetic", complete=complete, tick_ns=TICK_NS, last_tick_ns=99 * TICK_NS)
    report.restarted(f"{node.value} restarted", node, 49 * TICK_NS, 50 * TICK_NS)
    report.unexplained("lost", lost_at * TICK_NS, by, gap="lost beside the restart")
    report.settle()
    return report


def test_a_loss_within_reach_of_a_restart_that_could_lose_it_is_a_gap():
    for tick in (49 - REACH_BEFORE_TICKS, 49, 50, 50 + REACH_AFTER_TICKS):
        report = _settled(Node.OPTIMIZER, tick, LOST_SOLUTION)
        assert report.gaps == ["lost beside the restart"] and not report.failures, tick


def test_a_loss_out_of_reach_fails_however_the_run_restarted():
    for tick in (49 - REACH_BEFORE_TICKS - 1, 50 + REACH_AFTER_TICKS + 1, 90):
        report = _settled(Node.OPTIMIZER, tick, LOST_SOLUTION)
        assert report.failures == ["lost"] and report.verdict == "FAILED", tick


def test_a_restart_explains_only_what_that_node_could_lose():
    """A restarted setpoint node explains a missing decision, not a missing solution: the
    optimizer and the recorder were up (a forger's inserted activation buys no lost solutions)."""
    assert _settled(Node.SETPOINT, 50, LOST_SOLUTION).failures == ["lost"]
    assert _settled(Node.SETPOINT, 50, LOST_DECISION).gaps == ["lost beside the restart"]
    assert _settled(Node.RECORDER, 50, LOST_SOLUTION).gaps == ["lost beside the restart"]


def test_a_cut_end_explains_the_last_ticks_only():
    assert _settled(Node.SETPOINT, 99, LOST_SOLUTION, complete=False).gaps == ["lost beside the restart"]
    assert _settled(Node.SETPOINT, 80, LOST_SOLUTION, complete=False).failures == ["lost"]
