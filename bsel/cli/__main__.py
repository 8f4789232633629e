"""``python -m bsel.cli``: the same as the ``bsel`` console script."""

from bsel.cli import app

if __name__ == "__main__":  # pragma: no cover
    app()
