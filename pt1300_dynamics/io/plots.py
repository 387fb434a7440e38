"""Figures written to files: matplotlib on the non-interactive Agg backend, imported when used."""

from __future__ import annotations

__all__ = ['pyplot', 'save_figure']


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg backend (files only, no display needed)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, title=None, dpi=120):
    """Title, lay out, write ``path`` and free the figure."""
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
