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


#: genes drawn side by side in one row; more wrap into further rows (12 weighted genes in one
#: row made a figure too wide to read)
ROW = 6


def tree_figure(formula, title: str) -> str:
    """One figure: every gene's sub-tree side by side (at most :data:`ROW` to a row), joined at
    a root by the linker; with several rows each row's genes are joined by the linker first."""
    genes = formula.genes
    names = formula.feature_names
    rows = [genes[i:i + ROW] for i in range(0, len(genes), ROW)]
    link = "+" if formula.linker == "add" else "×"
    top = 1 if len(rows) > 1 else 0  # a level for the joint of the rows
    placed, links, widths, y0, k = [], [], [], top, 0
    for row in rows:
        nodes_r, edges_r, roots, left = [], [], [], 0.0
        for g in row:
            nodes, edges, width = layout(g, left)
            nodes_r += [(x, d + y0 + 1, n) for x, d, n in nodes]
            edges_r += [(x1, d1 + y0 + 1, x2, d2 + y0 + 1) for x1, d1, x2, d2 in edges]
            roots.append((next(x for x, d, _ in nodes if d == 0), y0 + 1, k))
            left += width + 0.6
            k += 1
        placed.append((nodes_r, edges_r, roots))
        links.append((sum(r[0] for r in roots) / len(roots), y0))
        widths.append(left)
        y0 = max(d for _, d, _ in nodes_r) + 1
    depth = y0 - 1
    width = max(widths)
    fig = _figure(max(4.0, 0.62 * width + 1.0), 0.75 * (depth + 1) + 0.9)
    ax = fig.add_subplot(1, 1, 1)
    joint_x = sum(x for x, _ in links) / len(links)
    for (nodes_r, edges_r, roots), (lx, ly) in zip(placed, links, strict=True):
        if top:
            ax.plot([joint_x, lx], [0, -ly], color="gray", lw=0.8, ls=":")
        for rx, ry, _ in roots:
            ax.plot([lx, rx], [-ly, -ry], color="gray", lw=0.8, ls=":")
        for x1, d1, x2, d2 in edges_r:
            ax.plot([x1, x2], [-d1, -d2], color="k", lw=0.7)
        for x, d, n in nodes_r:
            fc = "#cfe0ff" if n[0] == "f" else ("#d9f2d9" if n[0] == "x" else "#f0f0f0")
            ax.text(x, -d, _label(n, names), ha="center", va="center", fontsize=8,
                    bbox={"boxstyle": "round,pad=0.25", "fc": fc, "ec": "k", "lw": 0.6})
        for rx, ry, kk in roots:
            ax.text(rx, -ry + 0.55, f"gene {kk + 1}", ha="center", fontsize=7, color="gray")
    for lx, ly in [(joint_x, 0)] * top + links:
        ax.text(lx, -ly, link, ha="center", va="center", fontsize=10,
                bbox={"boxstyle": "circle", "fc": "#ffe9b3", "ec": "k"})
    ax.set_xlim(-0.3, width - 0.3)
    ax.set_ylim(-depth - 0.6, 0.6)
    ax.axis("off")
    a, b = float(formula.intercept), float(formula.slope)
    output = ("" if a == 0.0 and b == 1.0 else f"  (output = {a:.4g} + tree)" if b == 1.0
              else f"  (output = {a:.4g} + {b:.4g} × tree)")
    ax.set_title(title + output, fontsize=9)
    fig.tight_layout()
    return to_svg(fig)
