"""Pictures of a scene graph: Graphviz DOT text (no dependency) and a matplotlib image.

:func:`render` needs the optional extra ``delta-planning[plot]`` (matplotlib);
without it it raises :class:`SceneRenderError` saying how to install it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from delta.errors import DeltaError
from delta.scene.model import SceneGraph

__all__ = ["SceneRenderError", "render", "to_dot"]


class SceneRenderError(DeltaError, ImportError):
    """Rendering needs matplotlib, which is not installed (``pip install 'delta-planning[plot]'``)."""


def _q(s: str) -> str:
    return json.dumps(s)


def to_dot(scene: SceneGraph, *, items: bool = True) -> str:
    """Graphviz DOT text: rooms as boxes (clustered by floor), items as ellipses.

    Room connections are undirected edges; containment edges are dashed and
    labelled with their relation.
    """
    lines = [f"graph {_q(scene.name)} {{", "  node [fontsize=10];"]
    floors: dict[str | None, list[str]] = {}
    for r in scene.rooms:
        floors.setdefault(r.floor, []).append(r.name)
    agent_room = scene.agent.position if scene.agent else None
    for k, (floor, names) in enumerate(floors.items()):
        indent = "  "
        if floor is not None:
            lines.append(f"  subgraph cluster_{k} {{")
            lines.append(f"    label={_q(floor)};")
            indent = "    "
        for n in names:
            extra = ", style=bold" if n == agent_room else ""
            lines.append(f"{indent}{_q(n)} [shape=box{extra}];")
        if floor is not None:
            lines.append("  }")
    done: set[frozenset[str]] = set()
    for r in scene.rooms:
        for n in r.neighbors:
            e = frozenset((r.name, n))
            if e not in done:
                done.add(e)
                lines.append(f"  {_q(r.name)} -- {_q(n)};")
    if scene.agent is not None:
        a = scene.agent
        lines.append(f"  {_q(a.name)} [shape=diamond];")
        lines.append(f"  {_q(a.name)} -- {_q(a.position)} [style=dotted];")
    for h in scene.humans:
        lines.append(f"  {_q(h.name)} [shape=house];")
        lines.append(f"  {_q(h.name)} -- {_q(h.position)} [style=dotted];")
    if items:
        for it, loc in scene.iter_items():
            shape = "ellipse" if it.accessible else "plaintext"
            lines.append(f"  {_q(it.name)} [shape={shape}];")
            if loc.containers:
                lines.append(
                    f"  {_q(loc.containers[-1])} -- {_q(it.name)} "
                    f"[style=dashed, label={_q(it.relation)}];"
                )
            else:
                lines.append(f"  {_q(loc.room)} -- {_q(it.name)} [style=dashed];")
    lines.append("}")
    return "\n".join(lines) + "\n"


def render(scene: SceneGraph, path: str | Path, *, items: bool = True, **kwargs: Any) -> Path:
    """Draw ``scene`` to an image file (format from the suffix) with matplotlib.

    Rooms are squares, items circles, the agent's room is outlined.  Extra
    keyword arguments go to ``matplotlib.pyplot.figure``.
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise SceneRenderError(
            "render() needs matplotlib: pip install 'delta-planning[plot]'"
        ) from exc
    import networkx as nx

    g = scene.graph(items=items)
    pos = nx.spring_layout(g, seed=0)
    options: dict[str, Any] = {"figsize": (10, 8), **kwargs}
    fig = plt.figure(**options)
    try:
        rooms = [n for n, d in g.nodes(data=True) if d["type"] == "room"]
        its = [n for n, d in g.nodes(data=True) if d["type"] == "item"]
        agent_room = [scene.agent.position] if scene.agent else []
        nx.draw_networkx_nodes(g, pos, nodelist=rooms, node_shape="s", node_color="#9ecae1")
        nx.draw_networkx_nodes(g, pos, nodelist=agent_room, node_shape="s", node_color="#fd8d3c")
        nx.draw_networkx_nodes(g, pos, nodelist=its, node_size=80, node_color="#c7e9c0")
        nx.draw_networkx_edges(g, pos, alpha=0.6)
        nx.draw_networkx_labels(g, pos, font_size=7)
        fig.gca().set_axis_off()
        out = Path(path)
        fig.savefig(out, bbox_inches="tight")
    finally:
        plt.close(fig)
    return out
