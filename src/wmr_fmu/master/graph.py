"""Connection-graph analysis: algebraic loops, initialisation order, Gauss–Seidel order."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Edge:
    """A connection at variable level: ``source_instance.source_var -> target_instance.target_var``."""

    source_instance: str
    source_var: str
    target_instance: str
    target_var: str


def strongly_connected(nodes: Sequence[str], succ: Mapping[str, Sequence[str]]) -> list[list[str]]:
    """Tarjan's SCCs, returned in topological order (sources first), members in input order."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0
    position = {n: i for i, n in enumerate(nodes)}

    def visit(root: str) -> None:
        nonlocal counter
        work: list[tuple[str, int]] = [(root, 0)]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, i = work[-1]
            children = succ.get(node, ())
            if i < len(children):
                work[-1] = (node, i + 1)
                child = children[i]
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, 0))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == node:
                        break
                out.append(sorted(comp, key=position.__getitem__))

    for n in nodes:
        if n not in index:
            visit(n)
    out.reverse()
    return out


def find_algebraic_loop(
    edges: Sequence[Edge], feedthrough: Mapping[str, Mapping[str, Sequence[str]]]
) -> list[str] | None:
    """A cycle through connections and direct feed-through, as port names, or ``None``.

    ``feedthrough[instance][output]`` lists the inputs that output depends on directly.
    """
    succ: dict[str, list[str]] = {}
    nodes: list[str] = []

    def node(name: str) -> str:
        if name not in succ:
            succ[name] = []
            nodes.append(name)
        return name

    for e in edges:
        succ[node(f"{e.source_instance}.{e.source_var}")].append(
            node(f"{e.target_instance}.{e.target_var}")
        )
    for inst, outputs in feedthrough.items():
        for out, ins in outputs.items():
            for i in ins:
                succ[node(f"{inst}.{i}")].append(node(f"{inst}.{out}"))
    for comp in strongly_connected(nodes, succ):
        if len(comp) > 1:
            members = set(comp)
            # walk the cycle from its first member for a readable message
            path = [comp[0]]
            seen = {comp[0]}
            while True:
                nxt = next(n for n in succ[path[-1]] if n in members)
                if nxt in seen:
                    cycle = [*path[path.index(nxt):], nxt]
                    return cycle
                path.append(nxt)
                seen.add(nxt)
    return None


def feedthrough_instance_edges(
    edges: Sequence[Edge], feedthrough: Mapping[str, Mapping[str, Sequence[str]]]
) -> list[Edge]:
    """Connections whose target input feeds an output of its instance directly."""
    out = []
    for e in edges:
        deps = feedthrough.get(e.target_instance, {})
        if any(e.target_var in ins for ins in deps.values()):
            out.append(e)
    return out


def initialization_groups(
    instances: Sequence[str], edges: Sequence[Edge],
    feedthrough: Mapping[str, Mapping[str, Sequence[str]]],
) -> list[list[str]]:
    """Instances grouped for initial-value propagation, in dependency order.

    Only feed-through connections matter (an output that does not depend on its instance's
    inputs is known without them). A group with several members is an instance-level cycle
    that is *not* an algebraic loop at variable level; it is propagated by repeating the group
    as many times as it has members.
    """
    succ: dict[str, list[str]] = {n: [] for n in instances}
    for e in feedthrough_instance_edges(edges, feedthrough):
        if e.target_instance not in succ[e.source_instance]:
            succ[e.source_instance].append(e.target_instance)
    return strongly_connected(list(instances), succ)


def connected_feedthrough(
    names: Sequence[str], edges: Sequence[Edge],
    feedthrough: Mapping[str, Mapping[str, Sequence[str]]],
) -> dict[str, dict[str, Sequence[str]]]:
    """``feedthrough`` restricted to connections: outputs that feed one, on inputs fed by one.

    A coupling scheme waits for an instance only when a connected output depends on a connected
    input (an unconnected input keeps its start value): an instance whose feed-through outputs
    or inputs are not connected (the Model Exchange plant's ``v``, ``omega`` pass ``v_cmd``,
    ``omega_cmd`` through in ideal kinematic mode) is handled like a state-only instance, its
    recorded values those at the point before its new inputs.
    """
    sources = {(e.source_instance, e.source_var) for e in edges}
    targets = {(e.target_instance, e.target_var) for e in edges}
    out: dict[str, dict[str, Sequence[str]]] = {}
    for n in names:
        out[n] = {}
        for o, ins in feedthrough.get(n, {}).items():
            fed = tuple(i for i in ins if (n, i) in targets)
            if (n, o) in sources and fed:
                out[n][o] = fed
    return out


def has_feedthrough(feedthrough: Mapping[str, Sequence[str]]) -> bool:
    """Whether any output of an instance depends directly on one of its inputs."""
    return any(bool(ins) for ins in feedthrough.values())


def gauss_seidel_order(
    instances: Sequence[str], edges: Sequence[Edge],
    feedthrough: Mapping[str, Mapping[str, Sequence[str]]],
) -> list[str]:
    """The derived Gauss–Seidel order: direct-feed-through instances in dependency order, then
    the instances whose outputs depend on their state only (file order).

    A state-only instance already knows its outputs at a communication point before it steps,
    so nothing has to wait for it; a feed-through instance's outputs at the point need the
    current outputs of its sources, so it comes after the feed-through instances it reads.
    """
    ft = [n for n in instances if has_feedthrough(feedthrough.get(n, {}))]
    groups = initialization_groups(ft, [e for e in edges if e.source_instance in ft
                                        and e.target_instance in ft], feedthrough)
    ordered = [n for g in groups for n in g]
    return ordered + [n for n in instances if n not in set(ft)]
