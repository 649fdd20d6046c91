"""Who else is on the graph's topics: the command path's writers, checked against the ones the graph
has, and nodes that take the names of the graph's own.

DDS Security is not available in the pinned Jazzy wheels, so anyone on the domain can publish on
any topic. The graph knows its own participants: each topic of the command path has exactly one
writer, a node of the graph in the graph's namespace (``controller/setpoint``: the setpoint node;
every ``dcs/out/*`` topic, the frames, the read-back and the bridge's report: the DCS bridge). The
setpoint node watches what its decisions rest on: ``controller/solution`` (the optimizer) and
``plant/frame`` (the graph's one source: the twin, a replay or the bridge).
Any other writer is foreign; a second writer with the expected node's name, or a second node
with the name of one of the graph's nodes, is an impostor. The DCS side's own writers are on
``dcs/in/*`` (and /clock), which the graph reads and does not watch.

Pure logic over what the ROS graph API reports (``get_publishers_info_by_topic``,
``get_node_names_and_namespaces``); the nodes ask, this module judges.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass

from boiler_ctrl.core.health import HoldCause
from boiler_ctrl.core.reasons import ReasonCode

# the nodes of a controller's graph (a second one with any of these names in the namespace is not ours)
GRAPH_NODES = ("predictor", "optimizer", "setpoint", "recorder", "dcs_bridge", "plant_sim", "sensor_replay")


UNKNOWN_NAME = "_NODE_NAME_UNKNOWN_"  # what the graph API lists for a participant whose node it has not yet discovered


def full_name(namespace: str, name: str) -> str:
    """``/unit2/setpoint`` (``/setpoint`` in the root namespace); a writer whose node name has not
    been discovered yet is said to be one, not as the graph API's placeholder."""
    if name == UNKNOWN_NAME:
        return "a participant whose node name is not yet known"
    return f"{namespace.rstrip('/')}/{name}"


@dataclass(frozen=True)
class Finding:
    """Another participant where only the graph's own may be."""

    code: ReasonCode  # FOREIGN_PUBLISHER or DUPLICATE_NODE
    topic: str  # the topic (full name), or '' for a node name taken twice
    participant: str  # the other one's full node name (``several``: every writer's, one of them ours)
    several: bool = False  # writers of a topic whose one writer the graph does not know by name

    @property
    def text(self) -> str:
        if self.code is ReasonCode.DUPLICATE_NODE and not self.topic:
            return f"a second node named {self.participant}"
        if self.code is ReasonCode.DUPLICATE_NODE:
            return f"{self.topic}: a second publisher named {self.participant}"
        if self.several:
            return f"{self.topic}: {self.participant} publish there, where only the plant side's one writer may: stop the other"
        return f"{self.topic}: {self.participant} publishes there"


def foreign_writers(
    topic: str, writers: Iterable[str], expected: str | Collection[str], *, restarts_linger: bool = False
) -> list[Finding]:
    """``writers`` (full node names, one per publisher) of ``topic``, where only one publisher
    may be, of ``expected`` (or of one of several names: the frames' source is one of the graph's
    sources). With ``restarts_linger``, a second publisher of the same expected name is taken for
    a restarted node whose killed predecessor the graph still lists (for its DDS lease, about 20 s
    of wall time: at a fast replay, the rest of the run), not for an impostor; two different
    expected names (two sources) still are one too many."""
    allowed = {expected} if isinstance(expected, str) else set(expected)
    found, own = [], []
    for writer in writers:
        if writer not in allowed:
            found.append(Finding(ReasonCode.FOREIGN_PUBLISHER, topic, writer))
        else:
            own.append(writer)
    if len(set(own)) > 1 or (len(own) > 1 and not restarts_linger):
        found.append(Finding(ReasonCode.DUPLICATE_NODE, topic, own[-1]))
    return found


def second_writers(topic: str, writers: Iterable[str]) -> list[Finding]:
    """``writers`` of one of the DCS's tags, whose one writer the graph does not know by name: more
    than one name there is someone else writing the plant's values (which, taken, the bridge's own
    check would measure moves from). Which of them is the DCS cannot be told: both are named. A
    name twice is a restarted DCS side whose predecessor is still listed."""
    names = sorted(set(writers))
    return [Finding(ReasonCode.FOREIGN_PUBLISHER, topic, " and ".join(names), several=True)] if len(names) > 1 else []


def duplicate_nodes(nodes: Iterable[tuple[str, str]], namespace: str, names: Collection[str]) -> list[Finding]:
    """Nodes (``(name, namespace)`` as the graph API lists them, one entry per node) that take one
    of the graph's ``names`` in ``namespace`` more than once."""
    counts = Counter(full_name(ns, name) for name, ns in nodes)
    ours = {full_name(namespace, n) for n in names}
    return [Finding(ReasonCode.DUPLICATE_NODE, "", node) for node in sorted(ours) if counts[node] > 1]


def occupied(nodes: Iterable[tuple[str, str]], namespace: str, names: Collection[str] = GRAPH_NODES) -> list[str]:
    """The graph's node names already taken in ``namespace`` (another controller runs there)."""
    ours = {full_name(namespace, n) for n in names}
    return sorted({full_name(ns, name) for name, ns in nodes} & ours)


def cause_of(findings: Sequence[Finding]) -> HoldCause | None:
    """One HOLD cause naming every finding (its code: the first's), or None."""
    if not findings:
        return None
    unique = list(dict.fromkeys(findings))
    return HoldCause(unique[0].code, "; ".join(f.text for f in unique))


def elsewhere(topic_names: Iterable[str], wanted: Sequence[str]) -> list[str]:
    """Where else topics of the ``wanted`` names are published: the prefixes under which at least
    half of them appear with the same last two name parts (``/unit_2`` for ``/unit2/dcs/in/*``),
    most first. What a namespace or tag-map typo looks like from the graph's side."""
    tails = {"/" + "/".join(w.rsplit("/", 2)[-2:]): w for w in wanted}
    prefixes: Counter[str] = Counter()
    for name in topic_names:
        for tail, want in tails.items():
            if name != want and name.endswith(tail):
                prefixes[name[: -len(tail)] or "/"] += 1
    return [prefix for prefix, count in prefixes.most_common() if 2 * count >= len(wanted)]


@dataclass(frozen=True)
class WatchedTopic:
    topic: str  # full name
    writer: str  # the full node name that is its only writer


def watched_topics(writers: Mapping[str, Sequence[str]]) -> tuple[WatchedTopic, ...]:
    """``{writer full name: [topic full names]}`` as watched topics, each once."""
    seen: dict[str, str] = {}
    for writer, topics in writers.items():
        for topic in topics:
            seen.setdefault(topic, writer)
    return tuple(WatchedTopic(t, w) for t, w in seen.items())
