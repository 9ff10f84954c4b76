"""Figures for the report. Only this package imports matplotlib's pyplot (lazily).

:mod:`.core` holds the style and :func:`save_figure`; each other module holds the plots of one
part of the report (:mod:`.model`: notebook 04).
"""

from __future__ import annotations

from .core import SIDE_COLOURS, STYLE, save_figure, style, use_style
from .model import COMPONENT_LABELS, plot_component_fit, plot_model_components, plot_per_metre_model

__all__ = [
    "STYLE", "SIDE_COLOURS", "style", "use_style", "save_figure",
    "COMPONENT_LABELS", "plot_component_fit", "plot_model_components", "plot_per_metre_model",
]  # fmt: skip
