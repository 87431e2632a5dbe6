"""``save_figure``: a matplotlib figure as a small PNG for docs/results."""

from __future__ import annotations

from pathlib import Path

__all__ = ["save_figure"]


def save_figure(fig, path: Path, dpi: int = 100) -> Path:
    """Save ``fig`` to ``path`` and close it; a ``.png`` is stored with a 256-colour palette (no visible loss
    for line plots, about a third of the file)."""
    import matplotlib.pyplot as plt
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    if path.suffix == ".png":
        with Image.open(path) as image:
            palette = image.convert("RGB").quantize(256)
        palette.save(path, optimize=True)
    return path
