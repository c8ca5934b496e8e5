"""Expression-tree figures of a GEP formula, one sub-tree per gene joined by the linking
function (as the thesis's Figs. 8.8 and 8.9 draw them).

The trees are the decoded genes of :class:`gepwb.engine.karva.Formula` (``("f", name,
children)``, ``("x", index)``, ``("c", value)``); leaves are placed left to right, a parent
above the middle of its children. A function node is labelled by its primitive's record
(``Primitive.label``, :func:`gepwb.engine.primitives.tree_label`).
"""

from __future__ import annotations

from gepwb.engine.primitives import tree_label
from gepwb.report.figures import _figure, to_svg


def _label(node, names) -> str:
    if node[0] == "f":
        return tree_label(node[1])  # the record's label, else its name
    if node[0] == "x":
        return str(names[node[1]])
    return f"{node[1]:.3g}"


def layout(tree, x0: float = 0.0) -> tuple[list[tuple], list[tuple], float]:
    """(nodes [(x, depth, node)], edges [(x1, d1, x2, d2)], width in leaves)."""
    nodes: list[tuple] = []
    edges: list[tuple] = []

    def place(t, depth: int, left: float) -> tuple[float, float]:
        if t[0] != "f":
            nodes.append((left + 0.5, depth, t))
            return left + 0.5, left + 1.0
        xs, cur = [], left
        for ch in t[2]:
            cx, cur = place(ch, depth + 1, cur)
            xs.append(cx)
        x = sum(xs) / len(xs)
        nodes.append((x, depth, t))
        edges.extend((x, depth, cx, depth + 1) for cx in xs)
        return x, cur

    _, right = place(tree, 0, x0)
    return nodes, edges, right - x0


def tree_figure(formula, title: str) -> str:
    """One figure: every gene's sub-tree side by side, joined at a root by the linker."""
    genes = formula.genes
    names = formula.feature_names
    all_nodes, all_edges, roots, left = [], [], [], 0.0
    for g in genes:
        nodes, edges, width = layout(g, left)
        all_nodes += [(x, d + 1, n) for x, d, n in nodes]
        all_edges += [(x1, d1 + 1, x2, d2 + 1) for x1, d1, x2, d2 in edges]
        roots.append(next(x for x, d, _ in nodes if d == 0))
        left += width + 0.6
    depth = max(d for _, d, _ in all_nodes)
    fig = _figure(max(4.0, 0.62 * left + 1.0), 0.75 * (depth + 1) + 0.9)
    ax = fig.add_subplot(1, 1, 1)
    link_x = sum(roots) / len(roots)
    link = "+" if formula.linker == "add" else "×"
    for rx in roots:
        ax.plot([link_x, rx], [0, -1], color="gray", lw=0.8, ls=":")
    for x1, d1, x2, d2 in all_edges:
        ax.plot([x1, x2], [-d1, -d2], color="k", lw=0.7)
    ax.text(link_x, 0, link, ha="center", va="center", fontsize=10,
            bbox={"boxstyle": "circle", "fc": "#ffe9b3", "ec": "k"})
    for x, d, n in all_nodes:
        fc = "#cfe0ff" if n[0] == "f" else ("#d9f2d9" if n[0] == "x" else "#f0f0f0")
        ax.text(x, -d, _label(n, names), ha="center", va="center", fontsize=8,
                bbox={"boxstyle": "round,pad=0.25", "fc": fc, "ec": "k", "lw": 0.6})
    for k, rx in enumerate(roots):
        ax.text(rx, -0.45, f"gene {k + 1}", ha="center", fontsize=7, color="gray")
    ax.set_xlim(-0.3, left - 0.3)
    ax.set_ylim(-depth - 0.6, 0.6)
    ax.axis("off")
    scaled = formula.slope != 1.0 or formula.intercept != 0.0
    ax.set_title(title + (f"  (output = {formula.intercept:.4g} + {formula.slope:.4g} × tree)"
                          if scaled else ""), fontsize=9)
    fig.tight_layout()
    return to_svg(fig)
