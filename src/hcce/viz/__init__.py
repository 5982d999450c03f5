"""Figures and reports (model.md §1): ``report`` (``hcce report``, one self-contained HTML page),
``inspect`` (``hcce inspect``), ``structure`` (Fig. 1), ``activity`` (heat maps of eq. 4–6),
``fitness``, ``maze`` and ``trials`` (Figs. 5–6). matplotlib is imported lazily inside each
function, never on the core import path. See docs/report.md."""
