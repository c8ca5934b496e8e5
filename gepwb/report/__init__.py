"""Floor 3: the replication report's document model and its writers (HTML, Markdown, SVG).

:mod:`gepwb.report.doc` holds the blocks; :mod:`gepwb.report.html` and
:mod:`gepwb.report.markdown` render them; :mod:`gepwb.report.figures` and
:mod:`gepwb.report.trees` draw the figures as SVG; :mod:`gepwb.report.equations` turns SymPy
expressions into MathML (browsers render it natively) and LaTeX.
"""
